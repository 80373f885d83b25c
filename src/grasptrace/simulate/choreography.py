"""Human-like hand motion on a fine clock: reach, preshape, grasp, transport, release, depart.

Movements follow the minimum-jerk profile (Flash & Hogan 1985): bell-shaped speed, zero
velocity and acceleration at both ends. A reach curves through a pregrasp point so the hand
arrives along the grasp's approach direction; the hand opens during the first ~65 % of the
reach (peak aperture, the fingertip polygon area at its largest) and closes on the object as it
arrives. A carried object follows the hand rigidly. Physiological tremor (8-12 Hz, a fraction
of a millimetre) and a slow postural sway are added where the hand is not holding something
still against the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from grasptrace.simulate.scenes import SimulationError
from grasptrace.transforms import invert_transform, make_transform

__all__ = ["min_jerk", "Motion", "Choreographer"]


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk position profile 10τ³ − 15τ⁴ + 6τ⁵ on τ clipped to [0, 1]."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


def _slerp(R0: np.ndarray, R1: np.ndarray, s: np.ndarray) -> np.ndarray:
    rots = Rotation.from_matrix(np.stack([R0, R1]))
    return Slerp([0.0, 1.0], rots)(np.clip(s, 0.0, 1.0)).as_matrix()


@dataclass(frozen=True)
class Motion:
    """True motion on the fine clock.

    Attributes
    ----------
    t : (n,) float
        Times, s.
    T_W_H : (n, 4, 4) float
        Hand poses.
    glove : (n, 18) float
        Glove angles, rad.
    object_poses : dict of str to (n, 4, 4) float
        ``T_W_O`` of every object.
    """

    t: np.ndarray
    T_W_H: np.ndarray
    glove: np.ndarray
    object_poses: dict


class Choreographer:
    """Builds a motion piece by piece on a fine clock (``rate_hz``).

    Parameters
    ----------
    T_W_H0 : (4, 4) float
        Initial hand pose.
    glove0 : (18,) float
        Initial glove angles, rad.
    object_poses : dict of str to (4, 4) float
        Initial object poses.
    rate_hz : float
        Fine clock rate.
    """

    def __init__(self, T_W_H0, glove0, object_poses, rate_hz: float = 240.0) -> None:
        self.dt = 1.0 / rate_hz
        self._t = [np.array([0.0])]
        self._p = [np.asarray(T_W_H0, float)[None, :3, 3]]
        self._R = [np.asarray(T_W_H0, float)[None, :3, :3]]
        self._g = [np.asarray(glove0, float)[None]]
        self._carry = [np.array([-1])]
        self._still = [np.array([False])]
        self.names = list(object_poses)
        self.initial = {k: np.asarray(v, float) for k, v in object_poses.items()}
        self._carry_T = []  # per carry run: (object index, T_H_O or None, explicit poses)
        self._explicit = {}  # sample index -> (object index, pose)
        self._explicit_runs = []

    # -- state ---------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self._t[-1][-1])

    @property
    def T_W_H(self) -> np.ndarray:
        return make_transform(self._R[-1][-1], self._p[-1][-1])

    @property
    def glove(self) -> np.ndarray:
        return self._g[-1][-1].copy()

    def _n(self) -> int:
        return sum(len(a) for a in self._t)

    def _times(self, duration: float) -> np.ndarray:
        k = max(1, int(round(duration / self.dt)))
        return self.time + self.dt * np.arange(1, k + 1)

    def _append(self, t, p, R, g, carry=-1, still=False):
        self._t.append(t)
        self._p.append(p)
        self._R.append(R)
        self._g.append(g)
        self._carry.append(np.full(len(t), carry))
        self._still.append(np.full(len(t), still))

    def object_pose_now(self, name: str) -> np.ndarray:
        """The pose the object has at the current end of the motion (clean, no tremor)."""
        m = self._finish_objects(self._clean_T())
        return m[name][-1]

    # -- pieces --------------------------------------------------------------------------
    def hold(self, duration: float, *, still: bool = False, carry: str | None = None) -> None:
        """Stay put (``still``: holding something against the table; no tremor)."""
        t = self._times(duration)
        k = len(t)
        c = -1 if carry is None else self.names.index(carry)
        self._append(
            t,
            np.repeat(self._p[-1][-1:], k, 0),
            np.repeat(self._R[-1][-1:], k, 0),
            np.repeat(self._g[-1][-1:], k, 0),
            c,
            still,
        )

    def reach(
        self,
        T_target: np.ndarray,
        glove_open: np.ndarray,
        glove_grasp: np.ndarray,
        approach_W: np.ndarray,
        duration: float,
        *,
        pregrasp_m: float = 0.08,
        open_fraction: float = 0.65,
        close_lag: float = 0.2,
    ) -> float:
        """Reach to ``T_target`` and close the hand; returns the grasp time.

        The path is a quadratic Bézier through a pregrasp point ``pregrasp_m`` back along
        ``approach_W`` (and a little up), timed by minimum jerk; the fingers open until
        ``open_fraction`` of the reach and close from there until ``close_lag`` s after the
        hand arrives. The returned time is that moment: arrived and closed.
        """
        T_target = np.asarray(T_target, float)
        p0, p1 = self._p[-1][-1], T_target[:3, 3]
        a = np.asarray(approach_W, float)
        pre = p1 - pregrasp_m * a + np.array([0.0, 0.0, 0.3 * pregrasp_m])
        t = self._times(duration + close_lag)
        tau = (t - self.time) / duration
        s = min_jerk(tau)[:, None]
        p = (1 - s) ** 2 * p0 + 2 * s * (1 - s) * pre + s**2 * p1
        R = _slerp(self._R[-1][-1], T_target[:3, :3], min_jerk(tau / 0.9))
        g0 = self._g[-1][-1]
        t_open = open_fraction * duration
        u = (t - self.time) / t_open
        g_open = g0 + min_jerk(u)[:, None] * (glove_open - g0)
        v = (t - self.time - t_open) / (duration + close_lag - t_open)
        g = np.where(
            (u <= 1)[:, None],
            g_open,
            glove_open + min_jerk(v)[:, None] * (glove_grasp - glove_open),
        )
        still = tau > 1.0
        self._append(t[~still], p[~still], R[~still], g[~still])
        if still.any():
            self._append(t[still], p[still], R[still], g[still], still=True)
        return self.time

    def move(
        self,
        T_target: np.ndarray,
        duration: float,
        *,
        glove_target: np.ndarray | None = None,
        carry: str | None = None,
        lift_m: float = 0.0,
        carry_mode: str = "rigid",
        still: bool = False,
        v0: np.ndarray | None = None,
        v1: np.ndarray | None = None,
    ) -> None:
        """Move the hand to ``T_target`` by minimum jerk, optionally lifting over obstacles.

        With ``lift_m`` > 0 the hand rises first, travels, and comes down vertically (a
        transport). ``carry`` names an object that follows the hand (``carry_mode`` "rigid",
        or "translate": it follows the hand's displacement only, as a pushed object).
        ``v0`` / ``v1`` (3,) m/s: the hand's velocity at the start / end instead of rest (a
        movement that flows through a grasp or a release without stopping); the path is then
        the quintic Hermite curve with those end velocities and zero end accelerations (the
        minimum-jerk profile when both are zero); not with ``lift_m``.
        """
        T_target = np.asarray(T_target, float)
        p0, p1 = self._p[-1][-1], T_target[:3, 3]
        t = self._times(duration)
        s = min_jerk((t - self.time) / duration)
        if v0 is not None or v1 is not None:
            if lift_m > 0:
                raise SimulationError("move: end velocities and a lift cannot be combined")
            tau = np.clip((t - self.time) / duration, 0.0, 1.0)[:, None]
            z = np.zeros(3)
            w0 = duration * np.asarray(z if v0 is None else v0, float)
            w1 = duration * np.asarray(z if v1 is None else v1, float)
            h_v0 = tau - 6 * tau**3 + 8 * tau**4 - 3 * tau**5
            h_v1 = -4 * tau**3 + 7 * tau**4 - 3 * tau**5
            p = p0 + s[:, None] * (p1 - p0) + h_v0 * w0 + h_v1 * w1
            sr = s
        elif lift_m > 0:
            horiz = min_jerk((s - 0.12) / 0.76)
            bump = min_jerk(s / 0.4) - min_jerk((s - 0.6) / 0.4)
            p = p0 + horiz[:, None] * (p1 - p0) + lift_m * bump[:, None] * np.array([0, 0, 1.0])
            sr = horiz
        else:
            p = p0 + s[:, None] * (p1 - p0)
            sr = s
        R = _slerp(self._R[-1][-1], T_target[:3, :3], sr)
        g0 = self._g[-1][-1]
        g = g0 + s[:, None] * ((g0 if glove_target is None else glove_target) - g0)
        c = -1 if carry is None else self.names.index(carry)
        if c >= 0 and carry_mode == "translate":
            c = -2 - c  # negative codes below -1: translation-only carry
        self._append(t, p, R, g, c, still)

    def glove_to(
        self, glove_target: np.ndarray, duration: float, *, still: bool = True, carry=None
    ):
        """Change the glove angles only (minimum jerk), the hand staying put."""
        t = self._times(duration)
        s = min_jerk((t - self.time) / duration)[:, None]
        g0 = self._g[-1][-1]
        k = len(t)
        c = -1 if carry is None else self.names.index(carry)
        self._append(
            t,
            np.repeat(self._p[-1][-1:], k, 0),
            np.repeat(self._R[-1][-1:], k, 0),
            g0 + s * (glove_target - g0),
            c,
            still,
        )

    def explicit(self, name: str, t_rel: np.ndarray, gloves: np.ndarray, poses: np.ndarray):
        """Append samples with given glove angles and object poses (the hand stays put).

        Parameters
        ----------
        t_rel : (k,) float
            Times after the current end, s, increasing, > 0.
        gloves : (k, 18) float
        poses : (k, 4, 4) float
            The object's ``T_W_O`` at those times.
        """
        t = self.time + np.asarray(t_rel, float)
        k = len(t)
        start = self._n()
        self._append(
            t,
            np.repeat(self._p[-1][-1:], k, 0),
            np.repeat(self._R[-1][-1:], k, 0),
            gloves,
            -1,
            True,
        )
        self._explicit_runs.append((self.names.index(name), start, np.asarray(poses, float)))

    # -- result --------------------------------------------------------------------------
    def _clean_T(self) -> np.ndarray:
        return make_transform(np.concatenate(self._R), np.concatenate(self._p))

    def _finish_objects(self, T_W_H: np.ndarray) -> dict:
        carry = np.concatenate(self._carry)
        n = len(carry)
        poses = {k: np.repeat(v[None], n, 0) for k, v in self.initial.items()}
        explicit = {start: (j, P) for j, start, P in self._explicit_runs}
        i = 0
        current = {k: v.copy() for k, v in self.initial.items()}
        while i < n:
            if i in explicit:
                j, P = explicit[i]
                name = self.names[j]
                poses[name][i : i + len(P)] = P
                current[name] = P[-1]
                for other in self.names:
                    if other != name:
                        poses[other][i : i + len(P)] = current[other]
                i += len(P)
                continue
            c = carry[i]
            e = i
            while e < n and carry[e] == c and (e == i or e not in explicit):
                e += 1
            for name in self.names:
                poses[name][i:e] = current[name]
            if c != -1:
                j = c if c >= 0 else -2 - c
                name = self.names[j]
                T_ref = T_W_H[i - 1] if i > 0 else T_W_H[0]
                if c >= 0:
                    T_H_O = invert_transform(T_ref) @ current[name]
                    poses[name][i:e] = T_W_H[i:e] @ T_H_O
                else:
                    shift = T_W_H[i:e, :3, 3] - T_ref[:3, 3]
                    shift[:, 2] = 0.0  # a pushed object stays on the table
                    P = np.repeat(current[name][None], e - i, 0)
                    P[:, :3, 3] += shift
                    poses[name][i:e] = P
                current[name] = poses[name][e - 1].copy()
            i = e
        return poses

    def finish(
        self,
        rng: np.random.Generator,
        *,
        tremor_m: float = 0.00015,
        sway_m: float = 0.0008,
        tremor_deg: float = 0.15,
        glove_tremor_deg: float = 0.2,
    ) -> Motion:
        """The motion with tremor and sway added where the hand is not pressed still."""
        t = np.concatenate(self._t)
        if np.any(np.diff(t) <= 0):
            raise SimulationError("choreography produced non-increasing times")
        p = np.concatenate(self._p)
        R = np.concatenate(self._R)
        g = np.concatenate(self._g)
        still = np.concatenate(self._still).astype(float)
        # Envelope: 0 while still, 1 otherwise, with 0.15 s smooth transitions.
        k = max(1, int(0.15 / self.dt))
        box = np.ones(2 * k + 1)
        dilated = np.convolve(np.pad(still, k, mode="edge"), box, "same")[k:-k] > 0
        env = 1.0 - dilated.astype(float)
        env = np.convolve(np.pad(env, k, mode="edge"), box / box.sum(), "same")[k:-k]
        env = np.where(still > 0, 0.0, env)

        def band(freqs, amp, dims):
            out = np.zeros((len(t), dims))
            for f in freqs:
                ph = rng.uniform(0, 2 * np.pi, dims)
                a = amp * rng.uniform(0.5, 1.0, dims)
                out += a * np.sin(2 * np.pi * f * t[:, None] + ph)
            return out / np.sqrt(len(freqs))

        fast = rng.uniform(8, 12, 3)
        slow = rng.uniform(0.3, 1.5, 3)
        dp = band(fast, tremor_m, 3) + band(slow, sway_m, 3)
        dr = band(fast, np.radians(tremor_deg), 3) + band(slow, np.radians(2 * tremor_deg), 3)
        dg = band(fast, np.radians(glove_tremor_deg), g.shape[1])
        dg[:, 15:] = 0.0
        p = p + env[:, None] * dp
        R = Rotation.from_rotvec(env[:, None] * dr).as_matrix() @ R
        g = g + env[:, None] * dg
        T = make_transform(R, p)
        return Motion(t=t, T_W_H=T, glove=g, object_poses=self._finish_objects(T))
