"""What every emulator offers of its plant, whatever protocol its motor side speaks.

The SIL reads the ground truth through these, and the fault effects (:mod:`hil.faults.effects`)
jam, run away, slip or carry the robot through them; they act on the plant
(:class:`hil.plant.Plant`), which every emulator owns as ``_plant``, so the protocol never
enters into them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from hil.motors import WheelDrive
    from hil.plant import Plant, Truth


class PlantFaultHooks:
    """The ground truth, and jam, runaway, slip and placement of the emulated robot."""

    _plant: Plant

    @property
    def truth(self) -> Truth:
        """Ground truth now: pose, body velocity, wheel speeds at the wheel."""
        return self._plant.truth()

    def pose_and_velocity(self) -> tuple[float, float, float, float, float, float]:
        """Ground truth now as (x [m], y [m], φ [rad], vx [m/s], vy [m/s], Ω [rad/s]).

        The :attr:`truth` the SIL measures every tick, without building the record.
        """
        p = self._plant
        vx, vy, om = p.body_velocity()
        return p.x_m, p.y_m, p.phi_rad, vx, vy, om

    def _drive(self, wheel: int) -> WheelDrive:
        if wheel not in (1, 2, 3, 4):
            raise ValueError(f"wheels are 1..4, got {wheel}")
        return self._plant.drives[wheel - 1]

    def jam_wheel(self, wheel: int, jammed: bool) -> None:
        """Wheel ``wheel`` (1..4) stands still at once whatever it is told (a jam), or is free."""
        drive = self._drive(wheel)
        if jammed:
            drive.force(0.0, ignore_brake=True, instant=True)
        else:
            drive.release()

    def run_away(self, wheel: int, speed_rad_s: float | None, *, obey_disable: bool) -> None:
        """Wheel ``wheel``'s speed loop runs away toward ``speed_rad_s`` [rad/s at the wheel].

        ``obey_disable``: disabling (or the command timeout) still brakes it; False models a
        drive whose enable input is broken too. ``None`` ends the runaway.
        """
        drive = self._drive(wheel)
        if speed_rad_s is None:
            drive.release()
        else:
            drive.force(speed_rad_s, ignore_brake=not obey_disable)

    def set_slip(self, wheel: int, slip: float) -> None:
        """Extra slip of wheel ``wheel`` (0..1, fraction of its surface speed lost); 0 ends it."""
        self._drive(wheel)
        self._plant.set_extra_slip(wheel - 1, slip)

    def place(self, pose: tuple[float, float, float]) -> None:
        """Put the robot at ``pose`` (x [m], y [m], φ [rad]), as an operator would carry it."""
        self._plant.place(pose)
