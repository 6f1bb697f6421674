/* The plant's compiled kernel: one step of host/plant's linearly implicit midpoint integrator
 * (integrator.py) on the GVS model of rod.py, in one call. The numpy plant is the reference;
 * this is the same arithmetic in C99 (doubles), rounding aside.
 *
 * Twists and strains are ordered [w; v] (angular first, as in host/plant/lie.py). Units: SI
 * (m, rad, s, kg, N); strain coordinates as in host/plant/basis.py.
 *
 * The caller (host/plant/kernel_c/binding.py) owns every array: it fills sp_plant's constants
 * once, points the buffers at preallocated numpy arrays and sets q, v, f before each step.
 * Lines of this header are read as cffi's declarations: no macros besides the guard. */
#ifndef PLANT_KERNEL_H
#define PLANT_KERNEL_H

#include <stddef.h>

typedef struct sp_plant {
    /* dimensions */
    int n_modules;  /* N */
    int nm;         /* strain coordinates per module */
    int n_gauss;    /* Gauss points per module; each module has n_gauss + 1 intervals */
    /* model constants (rod.py ArmModel), per module (every module is the same) */
    const double *phi1;    /* (n_gauss + 1, 6, nm) Phi at each interval's first Magnus point */
    const double *phi2;    /* (n_gauss + 1, 6, nm) Phi at its second Magnus point */
    const double *half_h;  /* (n_gauss + 1) half interval length h / 2 [m] */
    const double *c_h2;    /* (n_gauss + 1) sqrt(3) / 12 h^2 [m^2] (Magnus commutator) */
    const double *wms;     /* (n_gauss, 6) Gauss weight [m] x section inertia [kg m, kg/m] */
    const double *gravity; /* (3) gravity in {S_0} [m/s^2] */
    const double *series;  /* (series_terms, 11) Taylor table of lie.py's coefficients */
    int series_terms;
    double series_limit;   /* [rad]: series below, closed forms at and above */
    /* integrator constants (integrator.py MidpointIntegrator), n = N nm */
    const double *stiffness;  /* (n) diagonal of K */
    const double *implicit;   /* (n) h^2 / 4 K + th h D, added to M in the solve */
    const double *d_explicit; /* (n) (1 - th) D */
    const double *limit;      /* (n) |q| beyond this is divergence */
    double dt_s;              /* step h [s] */
    double every_s;           /* full evaluations every this long [s] (evaluate_every h) */
    int correctors;           /* extra midpoint passes */
    int extrapolate_mass;     /* 1: M extrapolated like F; 0: M held */
    /* the step's input and output (n each) */
    double *q, *v;   /* state at the step start [strain, strain/s] */
    double *f;       /* generalised actuation force held over the step */
    double *q1, *v1; /* state at the step end (written by sp_step) */
    /* frames of the last evaluated state: nodes = Gauss points and tips, P = N (n_gauss + 1) */
    double *rot; /* (P, 3, 3) node rotations in {S_0} */
    double *pos; /* (P, 3) node positions in {S_0} [m] */
    /* the last two full evaluations (integrator.py _hist), oldest first after hist_last */
    double *hist_mass;  /* (2, n, n) M(q) */
    double *hist_force; /* (2, n) F(q, v) */
    double hist_t[2];   /* their times [s] */
    int hist_count;     /* 0, 1 or 2 */
    int hist_last;      /* slot of the newest */
    int end_full;       /* 1: the last step's end evaluation included M and F (newest slot) */
    /* scratch: mass (n, n) and force (n) of an unrecorded evaluation (sp_dynamics) */
    double *scratch_mass;
    double *scratch_force;
    double *work;       /* sp_work_doubles() doubles */
} sp_plant;

/* Doubles the work array needs for these dimensions. */
size_t sp_work_doubles(const sp_plant *p);

/* Node frames (p->rot, p->pos) at strain coordinates q (n). */
void sp_frames(sp_plant *p, const double *q);

/* Frames, M(q) and F(q, v) of the state (q, v) into p->rot, p->pos, p->scratch_mass and
 * p->scratch_force (nothing recorded). */
void sp_dynamics(sp_plant *p, const double *q, const double *v);

/* One step from (p->q, p->v) at time time_s [s] with force p->f: writes p->q1, p->v1 and the
 * frames there. Returns 0, or -1 for a non-finite state, or 1 + i for coordinate i beyond its
 * limit (the step is rejected: q1, v1 undefined, the frames still those of (q, v)). */
int sp_step(sp_plant *p, double time_s);

/* Forget the recorded evaluations (the state was set from outside). */
void sp_reset(sp_plant *p);

/* The plant's whole period with ideal sensors (host/plant/plant.py Plant.step): the command
 * check and clamp and the valves (actuation.py), the chamber-to-force map, sp_step, and the
 * readings (sensors.py: DESIGN.md's convention frames or the material ones, every plant step,
 * no noise, bias, quantisation or latency). The caller (binding.py CPlantPeriod) owns every
 * array and sets the constants once. Pressures in Pa; frames as sensors.py's SensorReadings. */
typedef struct sp_period {
    /* constants */
    double p_min_pa, p_max_pa, p_bias_pa; /* chamber limits and bias [Pa] */
    int valve_instant;   /* 1: time constant 0, the pressure is the command */
    double valve_decay;  /* exp(-h / tau) */
    double valve_mean;   /* (1 - exp(-h / tau)) tau / h: the step mean's share of the gap */
    const double *force_map; /* (n, 3 N) chamber dp [Pa] to generalised force */
    const int *tip_nodes;    /* (N) node index of each module's tip */
    int convention;          /* 1: convention frames (twist psi), 0: material frames */
    /* state, kept between periods (committed only when the step succeeds) */
    double *pressures; /* (N, 3) chamber pressures [Pa] */
    double *psi;       /* (N + 1) convention twists [rad], psi[0] = 0 */
    /* input */
    double *command;   /* (N, 3) pressure commands [Pa] */
    /* outputs of the last successful period */
    double *module_rot;  /* (N, 3, 3) pose of {S_i} in {S_i-1} */
    double *module_pos;  /* (N, 3) [m] */
    double *imu_gravity; /* (N, 3) gravity in {S_i-1} [m/s^2] */
    double *tip_rot;     /* (3, 3) {S_N} in {S_0} */
    double *tip_pos;     /* (3) [m] */
    int clamped;         /* 1: a command was clamped to the limits */
    /* scratch */
    double *work;        /* sp_period_work_doubles() doubles */
} sp_period;

/* Doubles the period's work array needs. */
size_t sp_period_work_doubles(const sp_plant *p);

/* One period from (p->q, p->v) at time_s [s] with s->command: writes p->q1, p->v1 (sp_step),
 * the pressures, psi and the readings. Returns 0; -2 - k if command k (flat index) is not
 * finite; or sp_step's code (-1, 1 + i), leaving pressures, psi and the readings untouched. */
int sp_period_step(sp_plant *p, sp_period *s, double time_s);

#endif
