"""The machine a rig is plugged into: the set-up checks and the udev rules."""
