"""The bus nodes that are not modules: the host commander, the tip tracker, the plant's HIL I/O
and the adapter that puts a firmware node's transmit port on a python-can bus.

They pack every frame with the firmware's own codecs (firmware/codec.py, helpers in
:mod:`packing`), so one implementation of the protocol writes everything on the bus.
"""
