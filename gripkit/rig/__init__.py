"""The rig: its file, its assembly from the devices, the lift between grasp and sub-trials."""
