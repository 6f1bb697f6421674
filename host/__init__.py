"""Host side of SoftArm-CAN: what is not a module (float reference, plant, tools)."""
