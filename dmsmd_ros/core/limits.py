"""The package's documented input limits — one place for every bound on what it reads.

Every number a scenario file, a parameter or a received message gives the estimator
is checked against these before anything is allocated or applied (docs/failures.md).
They are wide for real use (positions in metres: a site
of up to 1,000 km, noise standard deviations from 1 mm to 1 km) and narrow enough that no
accepted input can overflow, underflow or make a Cholesky factorization fail.
"""

from __future__ import annotations

import math

import numpy as np

#: a scenario (or any YAML the package reads) is at most this many bytes ...
MAX_FILE_BYTES = 8 * 1024 * 1024
#: ... nested at most this deep ...
MAX_YAML_DEPTH = 32
#: ... with at most this many scalars, sequences and mappings in all
MAX_YAML_NODES = 1_000_000

#: agents of a scenario: 2 .. MAX_AGENTS
MAX_AGENTS = 10_000
#: undirected edges of a scenario
MAX_EDGES = 100_000
#: floats of every agent's information matrix together (sum over agents of (|X_i| d)^2):
#: what the batch simulator holds; 400 MB
MAX_STATE_FLOATS = 50_000_000

#: |coordinate| of a true position
MAX_COORDINATE = 1e6
#: eigenvalues of a noise covariance (variance units: m^2, rad^2) ...
NOISE_VARIANCE = (1e-6, 1e6)
#: ... and its condition number
NOISE_CONDITION = 1e6
#: prior information lambda0 of every variable, and of an anchor's own variable
PRIOR_INFORMATION = (1e-6, 1e6)
ANCHOR_INFORMATION = (1e-6, 1e8)
#: constant step size a, or the a of a Robbins-Monro schedule
MAX_STEP_SIZE = 100.0

#: largest magnitude of any number in a received message
MAX_MAGNITUDE = 1e15
#: largest |z| component of a measurement (a relative position or a range: two coordinates within
#: the limits, plus noise)
MAX_MEASUREMENT = 2 * MAX_COORDINATE + 1e5
#: eigenvalues of a received information matrix (a marginal or a full estimate) ...
INFORMATION_EIGENVALUE = (1e-9, 1e15)
#: ... and its condition number
INFORMATION_CONDITION = 1e15


#: sensor readings (agent parameter ``input: sensors``, :mod:`dmsmd_ros.core.reading_windows`): at most this
#: many readings of one agent stamped in one window are kept (the rest are rejected as ``window_full``) ...
MAX_READINGS_PER_WINDOW = 1_000
#: ... and at most this many wait for their step, every window together (``backlog``)
MAX_PENDING_READINGS = 100_000
#: the window of a step, in seconds
READING_WINDOW = (1e-3, 3600.0)
#: a range or a bearing of neighbour j (:mod:`dmsmd_ros.core.referenced_readings`) is applied only when j is
#: a reference: the largest standard deviation of j's marginal times this is at most the distance between
#: the two ends' means; else it is withheld (and counted)
REFERENCE_SEPARATION = 2.0
#: the longest ``header.frame_id`` a reading names its peer with (longer: ``oversized``, unread)
MAX_FRAME_ID = 256


class LimitError(ValueError):
    """A value outside the package's documented limits; the message says which limit."""


def check_range(value: float, bounds: tuple[float, float], what: str) -> float:
    lo, hi = bounds
    if not (math.isfinite(value) and lo <= value <= hi):
        raise LimitError(f"{what} must lie in [{lo:g}, {hi:g}], got {value!r}")
    return float(value)


def covariance_problem(cov: np.ndarray) -> str | None:
    """Why ``cov`` is not an acceptable noise covariance (None when it is): finite,
    symmetric, eigenvalues in :data:`NOISE_VARIANCE`, condition at most :data:`NOISE_CONDITION`."""
    if not np.all(np.isfinite(cov)):
        return "covariance has non-finite entries"
    scale = max(1.0, float(np.max(np.abs(cov)))) if cov.size else 1.0
    if not np.allclose(cov, cov.T, rtol=0.0, atol=1e-12 * scale):
        return "covariance is not symmetric"
    eig = np.linalg.eigvalsh(0.5 * (cov + cov.T))
    lo, hi = NOISE_VARIANCE
    if eig[0] <= 0:
        return f"covariance is not positive definite (smallest eigenvalue {eig[0]:.3g})"
    if eig[0] < lo or eig[-1] > hi:
        return f"covariance eigenvalues must lie in [{lo:g}, {hi:g}], got {eig[0]:.3g} .. {eig[-1]:.3g}"
    if eig[-1] > NOISE_CONDITION * eig[0]:
        return f"covariance condition number {eig[-1] / eig[0]:.3g} exceeds {NOISE_CONDITION:g}"
    return None


def information_problem(info: np.ndarray) -> str | None:
    """Why a received information matrix is out of limits (None when it is within them):
    eigenvalues in :data:`INFORMATION_EIGENVALUE`, condition at most :data:`INFORMATION_CONDITION`.
    ``info`` is symmetric (checked before)."""
    eig = np.linalg.eigvalsh(info)
    lo, hi = INFORMATION_EIGENVALUE
    if not (eig[0] >= lo and eig[-1] <= hi):  # NaN fails too
        return f"information eigenvalues must lie in [{lo:g}, {hi:g}], got {eig[0]:.3g} .. {eig[-1]:.3g}"
    if eig[-1] > INFORMATION_CONDITION * eig[0]:
        return f"information condition number {eig[-1] / eig[0]:.3g} exceeds {INFORMATION_CONDITION:g}"
    return None

# ---- the mapping example (dmsmd_ros.mapping): checked before anything is built or allocated
#: robots of a mapping scenario: 1 .. MAX_MAP_ROBOTS
MAX_MAP_ROBOTS = 64
#: side of a floor (m)
MAX_FLOOR_SIZE = 1_000.0
#: wall segments of a floor
MAX_WALLS = 100_000
#: waypoints of one robot's trajectory
MAX_WAYPOINTS = 100_000
#: RBF feature points of a map (the weights are these plus one bias)
MAX_MAP_FEATURES = 100_000
#: beams of one LiDAR scan, and the largest range (m) of any range reading (LiDAR beam, camera sighting)
MAX_BEAMS = 10_000
MAX_RANGE = 1_000.0
#: labelled points of one robot's training stream, and of every robot's streams together
MAX_ROBOT_POINTS = 2_000_000
MAX_MAP_POINTS = 20_000_000
#: featurized entries (points x features within the kernel cutoff) held in memory at once: 4 GB
MAX_FEATURIZED = 250_000_000
#: kernel parameters gamma1 (amplitude) and gamma2 (inverse squared length, 1/m^2)
KERNEL_GAMMA = (1e-6, 1e6)
#: points per step (mini-batch) and steps of one run
MAX_BATCH = 100_000
MAX_MAP_STEPS = 100_000_000
#: prior information of every weight
WEIGHT_PRIOR_INFORMATION = (1e-6, 1e6)

# ---- recorded data files (dmsmd_ros.datasets): checked while a file is read, before anything is built
#: bytes of a data file once decompressed (a gzip bomb stops here), and characters of one of its lines
MAX_DATA_FILE_BYTES = 1 << 30
MAX_DATA_LINE_CHARS = 1 << 20
#: scans of one LiDAR log
MAX_LOG_SCANS = 200_000
#: the default largest distance (m) the sensor may move between two consecutive scans of a log; a
#: larger jump is a broken pose (a scenario may set its own, up to MAX_FLOOR_SIZE)
MAX_POSE_JUMP = 2.0
#: a log's largest reading is its "no return" value when at least this share of the readings equal
#: it exactly (a sensor's saturation code repeats; its farthest genuine returns do not)
NO_RETURN_MIN_SHARE = 1e-3
#: a landmark log's times (Unix seconds) lie in [0, MAX_LOG_TIME]
MAX_LOG_TIME = 1e11
#: the longest gap (s) between two ground-truth poses across which a sensor pose is interpolated;
#: a measurement inside a longer gap is skipped (and counted)
MAX_POSE_GAP = 0.5
#: subject and barcode numbers of a landmark dataset: 0 .. MAX_SUBJECT_ID
MAX_SUBJECT_ID = 1_000_000
#: landmarks of a landmark problem, and known-pose measurements of one run
MAX_LANDMARKS = 10_000
MAX_KNOWN_POSE_MEASUREMENTS = 10_000_000
#: steps (time windows) of a landmark run, and the shortest window (s)
MAX_WINDOWS = 10_000_000
MIN_WINDOW = 1e-3
