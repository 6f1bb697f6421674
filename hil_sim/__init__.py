"""Closes the loop: firmware nodes, the plant and the host tools run together."""
