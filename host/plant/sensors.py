"""Sensors of the plant: module relative tip poses, base IMUs, the tip tracker; CC fitting.

Frames. The rod's material frames are torsion-free, but DESIGN.md's convention gives a module's
tip frame as R = Rz(phi) Rx(k s) (twisted by phi about z relative to the material frame). The
sensors report "convention frames": frame {S_i} = material frame of the tip of module i
rotated by psi_i about its local z, psi_0 = 0, psi_i = azimuth of module i's tip z axis in its
own material base frame. Then for a constant-curvature module the relative pose of {S_i} in
{S_i-1} is exactly R = Rz(phi_i) Rx(k_i s_i), p = eq. (1), with phi_i = psi_i - psi_{i-1}, so the
firmware's CC inverse kinematics gives q = [k, phi, s]. Positions are unaffected. The azimuth
branch (psi or psi + pi, i.e. k of either sign) is chosen nearest the previous psi_i (continuity
in time, starting at 0), and psi_i is held while the module is straight (|sin bend| < 1e-9).
frames="material" reports the material frames instead.

Readings (SensorConfig): each of module pose, IMU and tracker has a sample rate (None = every
plant step; between samples the last sample is held), white Gaussian noise, a constant bias
(drawn once per reset with the given standard deviation), and quantisation (round to a multiple
of the quantum; rotation entries are quantised entry by entry). The tracker adds a latency: a
sample taken at t is delivered at t + latency. Rotation noise is exp(skew(n)) R, n ~ N(0, s^2 I).
All randomness comes from one numpy Generator seeded by the plant's seed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from host.plant import lie
from host.reference.kinematics import rot_z, wrap_angle

F64 = NDArray[np.float64]

STRAIGHT_SIN: float = 1.0e-9


def fit_cc(rot: ArrayLike, pos: ArrayLike, phi_hint: ArrayLike = 0.0) -> F64:
    """Constant-curvature q = [k, phi, s] (..., 3) fitted to relative tip poses (float).

    Same rule as the firmware's CC inverse kinematics: bend angle theta and plane phi from the
    tip z axis (R's third column = [sin th sin phi, -sin th cos phi, cos th]), of the branches
    (k, phi) and (-k, phi + pi) the one with phi nearest phi_hint [rad], phi = phi_hint when
    straight; arc length from the chord |p| = s sin(th/2) / (th/2). Valid for |k s| < pi.
    """
    r = np.asarray(rot, dtype=np.float64)
    p = np.asarray(pos, dtype=np.float64)
    if r.shape[-2:] != (3, 3) or p.shape[-1:] != (3,) or r.shape[:-2] != p.shape[:-1]:
        raise ValueError(
            f"fit_cc: rot (..., 3, 3) and pos (..., 3) must match, got {r.shape}, {p.shape}"
        )
    hint = np.broadcast_to(np.asarray(phi_hint, dtype=np.float64), p.shape[:-1])
    a, b, cz = r[..., 0, 2], -r[..., 1, 2], r[..., 2, 2]
    sin_abs = np.hypot(a, b)
    straight = sin_abs < STRAIGHT_SIN
    phi0 = np.where(straight, hint, np.arctan2(a, b))
    theta = np.arctan2(sin_abs, cz)
    flip = np.abs(wrap_angle(phi0 - hint)) > np.pi / 2.0
    phi = wrap_angle(np.where(flip, phi0 + np.pi, phi0))
    theta = np.where(flip, -theta, theta)
    half = theta / 2.0
    h2 = half * half
    sinc = np.where(
        np.abs(half) < 1e-3,
        1.0 - h2 / 6.0 + h2 * h2 / 120.0,
        np.sin(half) / np.where(half == 0, 1.0, half),
    )
    s = np.linalg.norm(p, axis=-1) / sinc
    return np.stack([theta / s, phi, s], axis=-1)


@dataclass(frozen=True)
class ChannelSpec:
    """One sensor channel: rate [Hz] (None: every step), noise/bias std, quantum (0: none)."""

    rate_hz: float | None = None
    noise: float = 0.0
    bias: float = 0.0
    quantum: float = 0.0
    rot_noise_rad: float = 0.0
    rot_bias_rad: float = 0.0
    rot_quantum: float = 0.0

    @property
    def ideal(self) -> bool:
        """No noise, bias or quantisation."""
        return (
            not (self.noise or self.bias or self.quantum or self.rot_noise_rad or self.rot_bias_rad)
            and not self.rot_quantum
        )

    def __post_init__(self) -> None:
        for name in ("noise", "bias", "quantum", "rot_noise_rad", "rot_bias_rad", "rot_quantum"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"ChannelSpec.{name} must be finite and >= 0, got {value!r}")
        if self.rate_hz is not None and not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"ChannelSpec.rate_hz must be None or > 0, got {self.rate_hz!r}")


@dataclass(frozen=True)
class SensorConfig:
    """Module pose [m, rad], IMU [m/s^2] and tracker [m, rad] channels; tracker latency [s]."""

    module: ChannelSpec = ChannelSpec()
    imu: ChannelSpec = ChannelSpec()
    tracker: ChannelSpec = ChannelSpec()
    tracker_latency_s: float = 0.0
    frames: str = "convention"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tracker_latency_s) and self.tracker_latency_s >= 0.0):
            raise ValueError(
                f"SensorConfig.tracker_latency_s must be >= 0, got {self.tracker_latency_s!r}"
            )
        if self.frames not in ("convention", "material"):
            raise ValueError(
                f"SensorConfig.frames must be 'convention' or 'material', got {self.frames!r}"
            )

    @staticmethod
    def realistic() -> SensorConfig:
        """Plausible setup: 1 kHz module sensors and IMU, 100 Hz EM tracker, 10 ms latency."""
        return SensorConfig(
            module=ChannelSpec(
                rate_hz=1000.0, noise=2e-4, quantum=2**-24, rot_noise_rad=2e-3, rot_quantum=2**-30
            ),
            imu=ChannelSpec(rate_hz=1000.0, noise=0.02, bias=0.05, quantum=0.0024),
            tracker=ChannelSpec(rate_hz=100.0, noise=5e-4, rot_noise_rad=3e-3),
            tracker_latency_s=0.01,
        )


@dataclass(frozen=True)
class SensorReadings:
    """What the modules and the tracker see at time_s (shapes for N modules; do not modify the
    arrays in place: a held sample is shared between readings).

    module_rot (N, 3, 3), module_pos (N, 3) [m]: pose of {S_i} in {S_i-1};
    imu_gravity (N, 3) [m/s^2]: gravity vector in each module's base frame {S_i-1};
    tracker_rot (3, 3), tracker_pos (3,) [m]: pose of {S_N} in {S_0} measured at tracker_time_s;
    module_fresh / imu_fresh / tracker_fresh: a new sample arrived this step;
    pressures_Pa (N, 3): chamber pressures now; clamped: the last command was clamped.
    """

    time_s: float
    module_rot: F64
    module_pos: F64
    imu_gravity: F64
    tracker_rot: F64
    tracker_pos: F64
    tracker_time_s: float
    module_fresh: bool
    imu_fresh: bool
    tracker_fresh: bool
    pressures_Pa: F64
    clamped: bool


class ConventionFrames:
    """Tracks the twists psi_i that map material frames to DESIGN.md's convention frames."""

    def __init__(self, n_modules: int) -> None:
        self.psi = np.zeros(n_modules + 1)

    def reset(self, psi: F64 | None = None) -> None:
        """Start from twists psi (N+1,) [rad] (psi[0] = 0), default all 0."""
        self.psi[:] = 0.0 if psi is None else psi

    def update(self, rot: F64) -> F64:
        """Twists psi (N+1,) for material frames rot (N+1, 3, 3) of {S_0..S_N} (state kept)."""
        rel = np.swapaxes(rot[:-1], -1, -2) @ rot[1:]
        a, b = rel[:, 0, 2], -rel[:, 1, 2]
        moving = np.hypot(a, b) >= STRAIGHT_SIN
        az = np.arctan2(a, b)
        prev = self.psi[1:]
        d = wrap_angle(az - prev)
        az = np.where(np.abs(d) > np.pi / 2.0, prev + wrap_angle(d + np.pi), prev + d)
        self.psi[1:] = np.where(moving, az, prev)
        return self.psi.copy()


class SensorSuite:
    """Turns ground-truth frames into sensor readings (noise, bias, quantisation, rate, latency)."""

    def __init__(self, n_modules: int, config: SensorConfig, rng: np.random.Generator) -> None:
        self.n = n_modules
        self.config = config
        self.rng = rng
        self.frames = ConventionFrames(n_modules)
        self._queue: deque[tuple[float, F64, F64]] = deque()
        self._last: dict[str, object] = {}
        self._next_sample: dict[str, float] = {}
        self._bias: dict[str, F64] = {}

    def reset(self, psi: F64 | None = None) -> None:
        """Forget samples, draw new biases; psi (N+1,) sets the frame twists."""
        self.frames.reset(psi)
        self._queue.clear()
        self._last.clear()
        self._next_sample = {"module": 0.0, "imu": 0.0, "tracker": 0.0}
        c = self.config
        n = self.n
        self._bias = {
            "module_pos": self.rng.normal(0.0, c.module.bias, (n, 3))
            if c.module.bias
            else np.zeros((n, 3)),
            "module_rot": self.rng.normal(0.0, c.module.rot_bias_rad, (n, 3))
            if c.module.rot_bias_rad
            else np.zeros((n, 3)),
            "imu": self.rng.normal(0.0, c.imu.bias, (n, 3)) if c.imu.bias else np.zeros((n, 3)),
            "tracker_pos": self.rng.normal(0.0, c.tracker.bias, 3)
            if c.tracker.bias
            else np.zeros(3),
            "tracker_rot": self.rng.normal(0.0, c.tracker.rot_bias_rad, 3)
            if c.tracker.rot_bias_rad
            else np.zeros(3),
        }

    def carry(self, old: SensorSuite) -> None:
        """Go on with ``old``'s sensors on this suite of another module count (a plant
        resized at its tip): the same random stream and sample grid; the biases and twists of
        the modules both have (an added module's bias drawn now, its twist the old tip's, as
        a straight module holds it); the tracker's biases and its last delivered sample
        (samples still in flight were of the old tip and are dropped). Module and IMU
        samples are taken afresh at the next read. Call on a fresh suite (instead of
        :meth:`reset`)."""
        self.rng = old.rng
        keep = min(self.n, old.n)
        c = self.config
        for key, spec_std in (("module_pos", c.module.bias), ("module_rot", c.module.rot_bias_rad),
                              ("imu", c.imu.bias)):
            bias = np.zeros((self.n, 3))
            bias[:keep] = old._bias[key][:keep]
            if spec_std and self.n > keep:
                bias[keep:] = self.rng.normal(0.0, spec_std, (self.n - keep, 3))
            self._bias[key] = bias
        self._bias["tracker_pos"] = old._bias["tracker_pos"].copy()
        self._bias["tracker_rot"] = old._bias["tracker_rot"].copy()
        self._next_sample = dict(old._next_sample)
        psi = np.full(self.n + 1, old.frames.psi[-1])
        psi[: keep + 1] = old.frames.psi[: keep + 1]
        self.frames.reset(psi)
        self._queue.clear()
        self._last.clear()
        if "tracker" in old._last:
            self._last["tracker"] = old._last["tracker"]

    def sensor_frames(self, rot: F64, pos: F64) -> tuple[F64, F64]:
        """Frames {S_0..S_N} (rotations (N+1, 3, 3), origins (N+1, 3)) as the sensors report."""
        if self.config.frames == "material":
            return rot, pos
        return rot @ rot_z(self.frames.update(rot)), pos

    def _due(self, name: str, spec: ChannelSpec, t: float, dt: float) -> bool:
        if spec.rate_hz is None:
            return True
        due = t + 0.5 * dt >= self._next_sample[name]
        while self._next_sample[name] <= t + 0.5 * dt:
            self._next_sample[name] += 1.0 / spec.rate_hz
        return due

    def _noisy_pose(self, spec: ChannelSpec, rot: F64, pos: F64, key: str) -> tuple[F64, F64]:
        if spec.ideal:
            return rot, pos
        p = pos + self._bias[key + "_pos"]
        if spec.noise:
            p = p + self.rng.normal(0.0, spec.noise, p.shape)
        rv = np.broadcast_to(self._bias[key + "_rot"], pos.shape)
        if spec.rot_noise_rad:
            rv = rv + self.rng.normal(0.0, spec.rot_noise_rad, pos.shape)
        r = rot
        if np.any(rv):
            r = lie.exp_se3(np.concatenate([rv, np.zeros_like(rv)], axis=-1))[0] @ rot
        if spec.quantum:
            p = np.round(p / spec.quantum) * spec.quantum
        if spec.rot_quantum:
            r = np.round(r / spec.rot_quantum) * spec.rot_quantum
        return r, p

    def read(
        self, t: float, dt: float, rot: F64, pos: F64, gravity: F64, pressures: F64, clamped: bool
    ) -> SensorReadings:
        """Readings at time t [s] from material frames {S_0..S_N} (rot, pos) and gravity (3,)."""
        c = self.config
        srot, spos = self.sensor_frames(rot, pos)
        base_t = np.swapaxes(srot[:-1], -1, -2)
        fresh = {}
        if self._due("module", c.module, t, dt) or "module" not in self._last:
            rel_r = base_t @ srot[1:]
            rel_p = lie.matvec(base_t, spos[1:] - spos[:-1])
            self._last["module"] = self._noisy_pose(c.module, rel_r, rel_p, "module")
            fresh["module"] = True
        if self._due("imu", c.imu, t, dt) or "imu" not in self._last:
            gl = base_t @ gravity
            if c.imu.bias:
                gl = gl + self._bias["imu"]
            if c.imu.noise:
                gl = gl + self.rng.normal(0.0, c.imu.noise, gl.shape)
            if c.imu.quantum:
                gl = np.round(gl / c.imu.quantum) * c.imu.quantum
            self._last["imu"] = gl
            fresh["imu"] = True
        if self._due("tracker", c.tracker, t, dt):
            r, p = self._noisy_pose(c.tracker, srot[-1], spos[-1], "tracker")
            self._queue.append((t, r, p))
        delivered = False
        while self._queue and self._queue[0][0] + c.tracker_latency_s <= t + 0.5 * dt:
            self._last["tracker"] = self._queue.popleft()
            delivered = True
        if "tracker" not in self._last:  # before the first delivery: the first sample, stale
            self._last["tracker"] = self._queue[0]
        mr, mp = self._last["module"]  # type: ignore[misc]
        tt, tr, tp = self._last["tracker"]  # type: ignore[misc]
        return SensorReadings(
            time_s=t,
            module_rot=mr,
            module_pos=mp,
            imu_gravity=self._last["imu"],  # type: ignore[arg-type]
            tracker_rot=tr,
            tracker_pos=tp,
            tracker_time_s=float(tt),
            module_fresh=bool(fresh.get("module", False)),
            imu_fresh=bool(fresh.get("imu", False)),
            tracker_fresh=delivered,
            pressures_Pa=pressures.copy(),
            clamped=clamped,
        )
