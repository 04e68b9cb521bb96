"""The simulated devices' settings a command can give: the stiffness of an elastic object between the emulated
gripper's fingers, the seed of the sensors' noise (the emulated gripper's model is the rig file's spec,
`gripkit.rig.bus.MODEL`). Specs in a module that imports only the spec module (the emulator and the renderer load
numpy), so the CLI builds `gripkit sim`'s options from them for `--help`."""

from gripkit.params import Param, seed

STIFFNESS = Param(float, "stiffness_n_per_mm", 20.0, "Stiffness of that object.", "N/mm", low=0, high=10_000,
                  low_open=True)
"""From foam (0.1 N/mm) to wood and steel parts (10^4 N/mm is far stiffer than the gel in series with it); its
default is `gripkit.sim.gripper_model.ElasticObject`'s."""
SENSOR_SEED = seed("Seed of the sensors' noise.")
