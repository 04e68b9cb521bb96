"""Contact area against normal force for every catalog object, as the closed loop's contact watch counts it.

    .venv/bin/python benches/bench_contact.py [--out contact_area.png] [--forces 0.25,0.5,...]

For each object and force, both grippers of a simulated world are set to the opening that produces that force
(the grip mechanics' own inverse), a simulated sensor (all camera effects on, as on the rig) renders agent 1's
frame, and `ContactArea` (the baselines' and the loop's contact measure, against a 10-frame no-contact
reference as the loop takes it) counts its contact pixels. Prints the table beside the loop's thresholds
(`GraspCriteria`: first touch in the approach, and in contact for a stable grasp), with the imprint depth and
half-width the contact model gives, and writes the plot (matplotlib, Agg).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gripkit.clock import SimClock
from gripkit.control.contact_area import ContactArea
from gripkit.control.loop import GraspCriteria
from gripkit.sim.catalog import load_catalog
from gripkit.sim.grip import ContactModel
from gripkit.sim.sensor import SimTactileSensor
from gripkit.sim.world import World

FORCES_N = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 7.5, 10.0)


def measure(name: str, forces: list[float]) -> list[tuple[float, int, float, float]]:
    """(force, contact px, imprint depth mm, imprint half-width mm) per force for one catalog object."""
    catalog = load_catalog()
    obj = catalog.get(name)
    model = ContactModel(obj, catalog.gel)
    clock = SimClock()
    world = World(obj, clock)
    opening = [obj.width_mm + 5.0]
    for agent in (1, 2):
        world.attach_opening(agent, lambda _t: opening[0])
    sensor = SimTactileSensor("SIM1-0001", world, 1, clock)
    sensor.start()
    contact = ContactArea([sensor.capture_reference(10)])
    rows = []
    for force in forces:
        opening[0] = obj.width_mm - model.closure_mm(force)
        world.reset()  # each force from a fresh grasp: no slip carried over
        clock.advance(0.2)
        frame = sensor.read_latest()
        truth = sensor.last_ground_truth
        assert truth is not None
        state = truth.contact
        rows.append((state.normal_force_n, contact.area_px(0, frame.image), state.gel_indentation_mm,
                     state.imprint_half_width_mm))
    sensor.close()
    return rows


def plot(results: dict[str, list[tuple[float, int, float, float]]], criteria: GraspCriteria, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for name, rows in results.items():
        ax.plot([r[0] for r in rows], [max(r[1], 1) for r in rows], marker="o", label=name)
    ax.axhline(criteria.contact_min_px, color="black", linestyle="--",
               label=f"in contact ({criteria.contact_min_px} px)")
    ax.axhline(criteria.approach_contact_px, color="grey", linestyle=":",
               label=f"first touch ({criteria.approach_contact_px} px)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("normal force per gripper (N)")
    ax.set_ylabel("contact area (px at 320×240; 0 drawn as 1)")
    ax.set_title("Simulated GelSight Mini: contact area against force")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("contact_area.png"), help="plot to write (PNG)")
    parser.add_argument("--forces", default=",".join(f"{f:g}" for f in FORCES_N), help="forces in N, comma-separated")
    args = parser.parse_args()
    forces = [float(f) for f in args.forces.split(",")]
    criteria = GraspCriteria()
    names = [n for n, o in load_catalog().objects.items() if not o.is_empty]
    results = {name: measure(name, forces) for name in names}
    print(f"contact area (px) against force; thresholds: first touch {criteria.approach_contact_px} px, "
          f"in contact {criteria.contact_min_px} px")
    print("| object | " + " | ".join(f"{f:g} N" for f in forces) + " |")
    print("|---|" + "---|" * len(forces))
    for name, rows in results.items():
        print(f"| {name} | " + " | ".join(str(r[1]) for r in rows) + " |")
    print("\nimprint depth (µm) / half-width (mm) from the contact model:")
    for name, rows in results.items():
        print(f"  {name:18s} " + "  ".join(f"{r[2] * 1000:.0f}/{r[3]:.1f}" for r in rows))
    plot(results, criteria, args.out)
    print(f"\nplot written to {args.out}")


if __name__ == "__main__":
    main()
