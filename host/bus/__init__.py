"""Bus tools that work on any python-can bus and any DBC of SoftArm's conventions.

Frame length (:mod:`bitlen`), the DBC files' generator (:mod:`dbcgen`) and what the tools read
from a DBC (:mod:`dbc_spec`), worst-case response times (:mod:`schedulability`), the static
budget of a configuration (:mod:`static_budget`), the logger (:mod:`logger`), reading logs back
(:mod:`log_reader`) and the log analysis of ``softarm report`` (:mod:`log_analysis`).
"""
