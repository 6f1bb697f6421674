/* The codes of what the host commands and the agent runs: the C99 twin of
 * firmware/commands.py (HostCommand's Mode, Strategy and Graph signals, uint8 on the wire). */
#ifndef SOFTARM_COMMANDS_H
#define SOFTARM_COMMANDS_H

#define MODE_STOP 0 /* chambers at the bias pressure */
#define MODE_START 1 /* the laws run */
#define MODE_HOLD 2 /* the configuration reference is frozen */

#define STRATEGY_CONSENSUS 0 /* the paper's (4): every module takes the same shape */
#define STRATEGY_BIPARTITE 1 /* the paper's (9): neighbours mirror each other (S-shape) */
#define STRATEGY_FORMATION 2 /* the paper's (10): offsets between reference tip positions */

#define GRAPH_PATH 0 /* module i talks to i - 1 and i + 1 */
#define GRAPH_ALL_TO_ALL 1 /* every module to every module */
#define GRAPH_LEADER_STAR 2 /* every follower to the leader (module N) */

#define LAW_DEFAULT 0 /* this project's leader law (DESIGN.md) */
#define LAW_PAPER 1 /* the paper's leader law as printed */

#endif
