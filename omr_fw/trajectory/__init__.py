"""The reference trajectory (paper eqs. 10-15), computed offline before the robot moves.

* :mod:`~omr_fw.trajectory.bezier`: Bézier curves of any degree, exact derivatives.
* :mod:`~omr_fw.trajectory.timing`: how the curve parameter maps to time (the speed limit).
* :mod:`~omr_fw.trajectory.arclength`: arc length both ways, s(u) and u(s).
* :mod:`~omr_fw.trajectory.profile`: a speed profile from rest to rest within the limits.
* :mod:`~omr_fw.trajectory.heading`: tangent, constant and scheduled headings.
* :mod:`~omr_fw.trajectory.reference`: desired pose, body-frame velocities and curvature per row.

Nothing on the robot imports this package: the firmware reads the baked tables
(:mod:`omr_fw.tables`) instead.
"""
