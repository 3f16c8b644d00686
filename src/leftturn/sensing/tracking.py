"""Tracking the front camera's detections, of opposing cars and of people on foot: noise
filtered before it is used.

Each frame's detections are noisy independently, so the speed of a car read off one frame
is off by the camera's full speed error, and an arrival time predicted from it by that
error times the horizon. A constant-speed Kalman filter per opposing vehicle, fed every
frame, brings both errors down; the controllers widen their predictions by the filter's
settled error, not the raw one. With a perfect camera the detections pass unchanged.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from leftturn.sensing.sensors import Detection, FrontReading
from leftturn.state import PersonSighting


@dataclass
class _Track:
    lane: int
    x: np.ndarray
    """[distance to the opposing stop line, m; speed, m/s]"""
    p: np.ndarray
    t_s: float


@dataclass
class DetectionTracker:
    """Constant-speed tracks of opposing vehicles from the front camera.

    Parameters
    ----------
    position_std_m, speed_std_mps
        The camera's error per detection (distance along the lane, speed).
    accel_std_mps2
        How much an opposing driver's speed may wander between frames (process noise).
    gate_m
        A detection further than this from every track's prediction starts a new track.
    """

    position_std_m: float
    speed_std_mps: float
    accel_std_mps2: float = 0.5
    gate_m: float = 6.0
    _tracks: list[_Track] = field(default_factory=list, init=False)
    _gains: dict = field(default_factory=dict, init=False, repr=False)
    _predicted: dict = field(default_factory=dict, init=False, repr=False)

    @property
    def exact(self) -> bool:
        return self.position_std_m == 0.0 and self.speed_std_mps == 0.0

    def _r(self) -> np.ndarray:
        return np.diag([max(self.position_std_m, 1e-3) ** 2, max(self.speed_std_mps, 1e-3) ** 2])

    @functools.cached_property
    def _r_fixed(self) -> np.ndarray:
        """:meth:`_r`, built once: read-only, the new tracks share it."""
        return _read_only(self._r())

    def _predict(self, tr: _Track, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        dt = t_s - tr.t_s
        f, q = _closing_matrices(dt, self.accel_std_mps2)
        # The covariance's prediction, like its gain, is the same for every track at the
        # same frame: computed once (see _gain).
        key = (tr.p.tobytes(), dt)
        p = self._predicted.get(key)
        if p is None:
            p = f @ tr.p @ f.T + q
            p.setflags(write=False)
            if len(self._predicted) >= 4096:
                self._predicted.clear()
            self._predicted[key] = p
        return f @ tr.x, p

    def steady_std(self, dt_s: float) -> tuple[float, float]:
        """(distance, speed) error of a settled track, m and m/s."""
        if self.exact:
            return 0.0, 0.0
        tr = _Track(0, np.zeros(2), self._r(), 0.0)
        r = self._r()
        for k in range(1, 1000):
            _, p = self._predict(tr, k * dt_s)
            gain = p @ np.linalg.inv(p + r)
            tr = _Track(0, np.zeros(2), (np.eye(2) - gain) @ p, k * dt_s)
        return math.sqrt(tr.p[0, 0]), math.sqrt(tr.p[1, 1])

    def update(self, reading: FrontReading) -> FrontReading:
        """Fuse one frame; return the tracked detections (the frame itself if exact)."""
        if self.exact:
            return reading
        t, r = reading.t_s, self._r_fixed
        predicted = [(tr, *self._predict(tr, t)) for tr in self._tracks]
        # The free tracks of each lane with their predicted distances as floats, in track
        # order: the gate compares the same differences as the arrays would, bit for bit,
        # without a NumPy scalar per pair.
        free: dict[int, list[tuple[int, float]]] = {}
        for i, (tr, x, _) in enumerate(predicted):
            free.setdefault(tr.lane, []).append((i, float(x[0])))
        kept: list[_Track] = []
        out: list[Detection] = []
        for det in sorted(reading.detections, key=lambda d: (d.lane, d.to_stop_line_m)):
            z0 = det.to_stop_line_m
            best, best_err = None, self.gate_m
            lane_free = free.get(det.lane, ())
            for k, (_, x0) in enumerate(lane_free):
                err = abs(x0 - z0)
                if err < best_err:
                    best, best_err = k, err
            z = np.array([z0, det.speed_mps])
            if best is None:
                x, p = z, r
            else:
                i, _ = lane_free.pop(best)
                _, x, p = predicted[i]
                gain, p = _gain(self._gains, p, r)
                x = x + gain @ (z - x)
            kept.append(_Track(det.lane, x, p, t))
            out.append(det._replace(to_stop_line_m=float(x[0]), speed_mps=max(0.0, float(x[1]))))
        # A car the camera no longer sees has left its view: its track ends.
        self._tracks = kept
        return FrontReading(t, tuple(out), reading.covered_m, reading.people, reading.walks)


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _gain(memo: dict, p: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Kalman gain and the updated covariance from a predicted covariance ``p``.

    Every track fed at the same frame rate runs through the same covariances, whatever it
    measured, so each is computed once per tracker (``memo``, keyed by the covariance's
    bits; ``r`` is the tracker's own): the same arrays, bit for bit, without an inverse per
    car or person per frame."""
    key = p.tobytes() + r.tobytes()
    hit = memo.get(key)
    if hit is None:
        gain = p @ np.linalg.inv(p + r)
        hit = (gain, (np.eye(2) - gain) @ p)
        for a in hit:
            a.setflags(write=False)  # shared by the tracks: never written in place
        if len(memo) >= 4096:  # a bound, should a covariance never settle
            memo.clear()
        memo[key] = hit
    return hit


@functools.lru_cache(maxsize=64)
def _closing_matrices(dt: float, accel_std: float) -> tuple[np.ndarray, np.ndarray]:
    """The transition and process noise of [distance to the line, speed]: the distance
    shrinks at the speed. Read-only: shared by every track and tracker."""
    f = np.array([[1.0, -dt], [0.0, 1.0]])
    q = accel_std**2 * np.array([[dt**4 / 4.0, -(dt**3) / 2.0], [-(dt**3) / 2.0, dt**2]])
    f.setflags(write=False)
    q.setflags(write=False)
    return f, q


def _cv_matrices(dt: float, accel_std: float) -> tuple[np.ndarray, np.ndarray]:
    """A constant-velocity model's transition and process noise for [position, speed]."""
    f = np.array([[1.0, dt], [0.0, 1.0]])
    q = accel_std**2 * np.array([[dt**4 / 4.0, dt**3 / 2.0], [dt**3 / 2.0, dt**2]])
    return f, q


@dataclass
class _PersonTrack:
    x: np.ndarray
    """[[x m, vx m/s], [y m, vy m/s]]: both axes share the one covariance."""
    p: np.ndarray
    t_s: float


@dataclass
class PeopleTracker:
    """Constant-velocity tracks of the people a front camera sees (``[pedestrians]``).

    Per frame the camera puts a person ``position_std_m`` off in each axis and its speed
    ``speed_std_mps`` off (its heading is exact): taken 3 sigmas, a person walking at
    1.3 m/s read off one frame may be standing, and so in the way. Each person's track
    (the camera re-identifies a person from frame to frame: tracks are kept by the
    person's id, association errors are not modelled) filters position and velocity in
    both axes; every sighting it returns carries its own track's error
    (:attr:`~leftturn.state.PersonSighting.position_std_m`, ``speed_std_mps``), the raw
    one on a person's first frame, so an envelope widens each person by what is known of
    it. SUMO's people change speed at once (they start from the kerb at their speed): the
    lag of a track is not in its error, and :mod:`~leftturn.planning.crosswalk` reckons a
    tracked walker's entry at the fastest walk. With a perfect camera the sightings pass
    unchanged.

    Parameters
    ----------
    position_std_m, speed_std_mps
        The camera's error per sighting (each axis; speed).
    accel_std_mps2
        How much a person's velocity may wander between frames (process noise).
    """

    position_std_m: float
    speed_std_mps: float
    accel_std_mps2: float = 1.0
    _tracks: dict[str, _PersonTrack] = field(default_factory=dict, init=False)
    _gains: dict = field(default_factory=dict, init=False, repr=False)

    @property
    def exact(self) -> bool:
        return self.position_std_m == 0.0 and self.speed_std_mps == 0.0

    def _r(self) -> np.ndarray:
        return np.diag([max(self.position_std_m, 1e-3) ** 2, max(self.speed_std_mps, 1e-3) ** 2])

    @functools.cached_property
    def _r_fixed(self) -> np.ndarray:
        """:meth:`_r`, built once: read-only, the new tracks share it."""
        return _read_only(self._r())

    def steady_std(self, dt_s: float) -> tuple[float, float]:
        """(position per axis, speed) error of a settled track, m and m/s."""
        if self.exact:
            return 0.0, 0.0
        f, q = _cv_matrices(dt_s, self.accel_std_mps2)
        r = self._r()
        p = r
        for _ in range(1000):
            p = f @ p @ f.T + q
            p = (np.eye(2) - p @ np.linalg.inv(p + r)) @ p
        return math.sqrt(p[0, 0]), math.sqrt(p[1, 1])

    def update(self, t_s: float, people: tuple[PersonSighting, ...]) -> tuple[PersonSighting, ...]:
        """Fuse one frame's sightings at ``t_s``; return them tracked (as they are if the
        camera is exact). A person the camera no longer sees has left its view: its track
        ends."""
        if self.exact:
            return people
        r = self._r_fixed
        kept: dict[str, _PersonTrack] = {}
        out = []
        for s in people:
            heading = math.radians(s.angle_deg)
            z = np.array(
                [
                    [s.x_m, s.speed_mps * math.sin(heading)],
                    [s.y_m, s.speed_mps * math.cos(heading)],
                ]
            )
            tr = self._tracks.get(s.pid)
            if tr is None or t_s <= tr.t_s:
                x, p = z, r
            else:
                f, q = _cv_matrices(t_s - tr.t_s, self.accel_std_mps2)
                gain, p = _gain(self._gains, f @ tr.p @ f.T + q, r)
                x = tr.x @ f.T
                x = x + (z - x) @ gain.T
            kept[s.pid] = _PersonTrack(x, p, t_s)
            out.append(
                s._replace(
                    x_m=float(x[0, 0]),
                    y_m=float(x[1, 0]),
                    speed_mps=float(math.hypot(x[0, 1], x[1, 1])),
                    position_std_m=math.sqrt(p[0, 0]),
                    speed_std_mps=math.sqrt(p[1, 1]),
                )
            )
        self._tracks = kept
        return tuple(out)
