"""The simulated devices' settings a command can give: the emulated gripper's model, the stiffness of an elastic
object between its fingers, the seed of the sensors' noise. Specs in a module that imports only the spec module
and the drivers' stdlib-only bus numbers (the emulator, the codec and the renderer load numpy), so the CLI builds
`gripkit sim`'s options from them for `--help`."""

from gripkit.drivers.robotiq.bus import DEFAULT_MODEL, MODELS
from gripkit.params import Param, seed

MODEL = Param(str, "model", DEFAULT_MODEL, "Gripper model.", choices=MODELS)
STIFFNESS = Param(float, "stiffness_n_per_mm", 20.0, "Stiffness of that object.", "N/mm", low=0, high=10_000,
                  low_open=True)
"""From foam (0.1 N/mm) to wood and steel parts (10^4 N/mm is far stiffer than the gel in series with it); its
default is `gripkit.sim.gripper_model.ElasticObject`'s."""
SENSOR_SEED = seed("Seed of the sensors' noise.")
