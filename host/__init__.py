"""Host side of SoftArm-CAN: everything that is not a module's firmware.

``bus/`` the bus tools, ``reference/`` the float64 reference of the kinematics and laws,
``plant/`` the Cosserat plant, ``nodes/`` the bus nodes that are not modules (commander, tip
tracker, plant I/O, the firmware's transmit port on python-can).
"""
