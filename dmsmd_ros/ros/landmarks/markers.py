"""A landmark robot's estimate as a ``visualization_msgs/MarkerArray`` (frame ``map``; RViz, Foxglove).

Namespaces (ids fixed, so each array replaces the previous one in place): ``landmarks`` id 0 — a
``SPHERE_LIST`` of the means of every landmark the robot holds; ``ellipse`` id ``v`` — a ``LINE_STRIP``,
the 2-sigma ellipse of landmark ``v``'s marginal covariance; ``label`` id ``v`` — the landmark's id.
The CDR bytes are written by :func:`dmsmd_ros.ros.recording.markers.encode` (msg_schemas/markers.md).
"""

from __future__ import annotations

import numpy as np

from ..recording.markers import LINE_STRIP, SPHERE_LIST, TEXT_VIEW_FACING, MarkerSpec, _xyz, ellipse, encode

#: one colour per robot (tab10's first five, then grey)
ROBOT_RGBA = ((0.12, 0.47, 0.71, 1.0), (1.0, 0.5, 0.05, 1.0), (0.17, 0.63, 0.17, 1.0), (0.84, 0.15, 0.16, 1.0),
              (0.58, 0.4, 0.74, 1.0))
SIZE = 0.08  # metres: the landmarks are a few metres apart
SIGMA = 2.0


def landmark_markers(robot: int, ids: np.ndarray, means: np.ndarray, covs: np.ndarray, stamp_ns: int) -> bytes:
    """CDR bytes of the markers of ``robot``'s landmark means ``(k, 2)`` and covariances ``(k, 2, 2)``."""
    rgba = ROBOT_RGBA[robot] if robot < len(ROBOT_RGBA) else (0.5, 0.5, 0.5, 1.0)
    specs = [MarkerSpec("landmarks", 0, SPHERE_LIST, rgba, (SIZE,) * 3, points=_xyz(means))]
    for v, m, c in zip(np.asarray(ids).tolist(), means, covs, strict=True):
        pts = _xyz(ellipse(m, c, SIGMA)) if np.all(np.isfinite(c)) else np.zeros((0, 3))
        specs.append(MarkerSpec("ellipse", int(v), LINE_STRIP, rgba, (0.2 * SIZE, 0.0, 0.0), points=pts))
        specs.append(MarkerSpec("label", int(v), TEXT_VIEW_FACING, rgba, (0.0, 0.0, 2.0 * SIZE),
                                position=(float(m[0]), float(m[1]) + 2.0 * SIZE, 0.0), text=str(int(v))))
    return encode(specs, stamp_ns)


__all__ = ["landmark_markers"]
