"""How far the plant's integration sub-step moves the simulated robot: the error of each step.

``python bench/plant_step.py [--reference-step S]`` prints, for sub-steps of 1, 2, 5 and 10 ms,
the largest deviation of the plant's pose from a reference integration with a very fine step
(20 µs by default), over the whole paper trajectory at 100 Hz on the default plant; then one
JSON line.

Why open loop: in the SIL the firmware reacts to the pose it is sent, so two sub-steps would
give two slightly different missions and their difference would mix control and integration.
Here the wheel targets the motor controllers applied in one SIL run (every tick: the four
targets, and whether the drives were braking because the motors were disabled) are recorded
and replayed into fresh plants that differ only in their sub-step. The replay is checked first:
at the SIL's own sub-step it must reproduce the SIL's ground truth bit for bit, tick by tick,
so the recorded inputs are exactly what the plant saw.

What the numbers are for: :class:`hil.plant.Plant` integrates each wheel exactly and moves the
body along the arc of the sub-step's mean velocity, which is off by O(h³) per sub-step while the
wheel speeds change. The default ``integration_step_s`` is chosen from this table: its error
must stay far below what anything in the loop can resolve (the pose source's quantum is
0.1 mm, the encoder's about 0.05 mm of wheel travel at the rim).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

_HERE = Path(__file__).resolve().parent
if sys.path and Path(sys.path[0]).resolve() == _HERE:
    sys.path[0] = str(_HERE.parent)   # import bench.* as a package, never shadow a top module
elif str(_HERE.parent) not in sys.path:
    sys.path.insert(0, str(_HERE.parent))

from bench.common import Row, paper, print_table, progress  # noqa: E402
from hil.emulator import Emulator  # noqa: E402
from hil.plant import Plant  # noqa: E402
from hil.plant_config import PlantConfig, load_plant  # noqa: E402
from hil.sil import run_sil  # noqa: E402
from omr_fw.runtime.firmware import Firmware  # noqa: E402

STEPS_S = (0.001, 0.002, 0.005, 0.010)
RATE_HZ = 100.0

Pose = tuple[float, float, float]
#: Per tick: the four wheel targets [rad/s at the wheel] and whether the motors were enabled.
Inputs = tuple[tuple[float, float, float, float], bool]


@dataclasses.dataclass
class Recording:
    """What the plant was told every tick of one SIL run, and where it was at each tick's end."""

    start: Pose
    period_ns: int
    inputs: list[Inputs]
    truth: list[Pose]


def record(plant: PlantConfig) -> Recording:
    """One SIL run of the paper trajectory, watching the emulator after every tick."""
    cfg, tables = paper(RATE_HZ)
    inputs: list[Inputs] = []
    truth: list[Pose] = []
    start: list[Pose] = []

    def watch(k: int, fw: Firmware, emu: Emulator) -> None:  # noqa: ARG001
        x, y, phi, *_ = emu.pose_and_velocity()
        if not start:
            start.append((x, y, phi))
        if inputs:  # the plant's pose now is the end of the previous tick's interval
            truth.append((x, y, phi))
        inputs.append((emu.setpoints_rad_s, emu.enabled))

    run_sil(cfg, plant, tables, observer=watch)
    inputs.pop()    # the last tick's targets act beyond the run's end
    return Recording(start=start[0], period_ns=round(1e9 / RATE_HZ), inputs=inputs,
                     truth=truth)


def replay(rec: Recording, plant: PlantConfig) -> list[Pose]:
    """The poses at every tick's end of a fresh plant fed the recorded targets."""
    cfg, _ = paper(RATE_HZ)
    p = Plant(cfg, plant, rec.start)
    out: list[Pose] = []
    for k, (targets, enabled) in enumerate(rec.inputs):
        for drive, target in zip(p.drives, targets, strict=True):
            if enabled:
                drive.set_target(target)
            else:
                drive.brake()
        p.advance_to((k + 1) * rec.period_ns)
        out.append((p.x_m, p.y_m, p.phi_rad))
    return out


def deviation(poses: list[Pose], ref: list[Pose]) -> tuple[float, float]:
    """Largest position [m] and heading [rad] difference between two pose series."""
    pos = max(math.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(poses, ref, strict=True))
    head = max(abs(a[2] - b[2]) for a, b in zip(poses, ref, strict=True))
    return pos, head


def main(argv: list[str] | None = None) -> int:
    """Print the table and the JSON line; exit 1 if the replay does not reproduce the SIL."""
    ap = argparse.ArgumentParser(prog="python bench/plant_step.py", description=__doc__.split(
        "\n")[0])
    ap.add_argument("--reference-step", type=float, default=2e-5, metavar="S",
                    help="sub-step of the reference integration [s] (default 2e-5)")
    args = ap.parse_args(argv)
    if not 0.0 < args.reference_step <= 1e-3:
        ap.error(f"--reference-step must be in (0, 0.001] s, got {args.reference_step}")
    default = load_plant("default")
    progress("recording one SIL run on the default plant")
    rec = record(default)
    if replay(rec, default) != rec.truth:
        print("the replay at the SIL's own sub-step differs from the SIL's ground truth: the "
              "recorded inputs are not what the plant saw", file=sys.stderr)
        return 1
    progress(f"reference integration at {args.reference_step * 1e6:g} µs")
    ref = replay(rec, dataclasses.replace(default, integration_step_s=args.reference_step))
    rows: list[Row] = []
    result: dict[str, Any] = {"reference_step_s": args.reference_step, "ticks": len(rec.inputs),
                              "default_step_s": default.integration_step_s, "steps": {}}
    for step in STEPS_S:
        pos, head = deviation(replay(rec, dataclasses.replace(default, integration_step_s=step)),
                              ref)
        mark = " (default)" if step == default.integration_step_s else ""
        rows.append(Row(f"sub-step {step * 1e3:g} ms{mark}",
                        f"{pos * 1e6:.3f} µm, {head:.1e} rad"))
        result["steps"][f"{step:g}"] = {"max_pos_dev_m": pos, "max_heading_dev_rad": head}
    print_table(f"plant pose deviation from a {args.reference_step * 1e6:g} µs integration, "
                f"paper trajectory, {len(rec.inputs)} ticks at {RATE_HZ:g} Hz", rows)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
