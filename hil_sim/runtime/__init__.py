"""Wall-clock runtime: the firmware nodes, the plant and the host on real python-can buses."""
