"""Force plates -> the ground reaction on each foot, in OpenSim axes.

Sign convention (checked on real files)
    :func:`limb.io.c3d.read_c3d` returns what ezc3d computes: ``F = R f`` and ``M = R (m + f x o)``
    from the plate's channels ``f, m`` (plate axes ``R`` from ``FORCE_PLATFORM:CORNERS``, ``o``
    its ``ORIGIN``), with no change of sign. Whether that is the load on the plate or the
    reaction on the foot depends on the plate's maker and the lab's set-up: the three Vicon
    Nexus files of OpenSim's tests (``walking2.c3d``, ``walking5.c3d``, ``test_walking.c3d``)
    give +z (up) during support, i.e. already the reaction on the foot. Here the reaction is
    what is written: the plate's sign ``s`` is +1 when its vertical force points up while it is
    loaded (the samples with at least half the largest vertical force), else -1
    (``sign="auto"``); ``"reaction"`` / ``"load"`` state it.

Per plate, in OpenSim axes (``n`` the plate's upward normal, ``c`` its surface centre)
    1. zero offset (``zero="auto"``): the mean force and moment over the samples where both
       feet are more than 0.25 m (horizontally) from the plate -- the plate is surely unloaded
       -- are subtracted (OpenSim's Vicon files: 14-20 N); ``"none"`` keeps them;
    2. ``F' = s F``, ``M' = s M`` (about ``c``); loaded where ``F'.n > threshold`` (20 N);
    3. centre of pressure ``p = c + (n x M') / (n . F')`` and the free moment about it
       ``T = M' - (p - c) x F'`` (along ``n``), on the loaded samples;
    4. contacts: runs of loaded samples (gaps under 20 ms bridged, runs under 20 ms dropped).
       Each contact goes to the foot whose nearest marker is closest (3-D) to the centre of
       pressure in the most frames of the contact: at least 80 % of them, within 0.25 m;
       otherwise it stays unassigned (both feet on the plate, or no foot near) and the report
       says so. It also stays unassigned when another reading of the plate's corners (their
       order shifted or reversed: the axes turned about the normal or flipped about a side)
       puts the centre of pressure much nearer the feet (:func:`axes_doubt`): misordered
       ``FORCE_PLATFORM:CORNERS`` mirror or turn the shear and the centre of pressure.
       A contact is *partial* when a low marker (< 0.10 m above the surface) of its foot
       lies more than 5 cm outside the plate: the plate then sees only part of that foot's load.

Per foot
    The sum of its plates' loads; with two plates at once the combined load acts at the point
    of the floor where its moment has no horizontal part, plus a vertical free moment. Where the
    foot is unloaded the force and free moment are 0 and the centre of pressure is held at its
    last (before the first contact: its first) value, so the files have no gaps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from limb.errors import DataFileError, InputError
from limb.io.c3d import ForcePlate
from limb.io.loads import FootLoads
from limb.io.trc import MarkerData
from limb.lab.axes import LabAxes
from limb.lab.names import BodyMap, foot_markers

__all__ = ["FOOT_BODIES", "MOT_PREFIX", "Contact", "GroundLoads", "PlateResult", "axes_doubt",
           "ground_loads"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

FOOT_BODIES = {"right": "calcn_r", "left": "calcn_l"}
MOT_PREFIX = {"right": "", "left": "1_"}
"""Column prefixes of each foot in the loads ``.mot`` (as OpenSim's example ``subject01``:
``ground_force_vx`` on ``calcn_r``, ``1_ground_force_vx`` on ``calcn_l``)."""

THRESHOLD_N = 20.0
AWAY_M = 0.25
"""Zero offsets are taken where both feet are farther than this from the plate."""
NEAR_M = 0.25
"""A contact goes to a foot only if its nearest marker is within this of the CoP."""
SHARE = 0.8
LOW_M = 0.10
OUTSIDE_M = 0.05
"""A low foot marker farther than this outside a plate makes the contact partial (markers sit
on the skin a few centimetres beyond the outline of the sole)."""
GAP_S = 0.02


@dataclass(frozen=True)
class Contact:
    """One loaded run of a plate: ``plate`` (1-based), ``start``/``stop`` [s], the ``foot``
    it was given to ("right", "left" or "" if none), the ``share`` of its frames in which that
    foot was nearest, the median distance [m] of its nearest marker to the CoP, the peak
    vertical force [N], ``partial`` (a note when the foot overhangs the plate, else "") and
    ``reason`` (why it is unassigned, else "")."""

    plate: int
    start: float
    stop: float
    foot: str
    share: float
    distance: float
    peak: float
    partial: str = ""
    reason: str = ""

    def describe(self) -> str:
        who = f"{self.foot} foot" if self.foot else "no foot"
        text = (f"plate {self.plate} {self.start:.3f}-{self.stop:.3f} s -> {who} "
                f"(peak {self.peak:.0f} N")
        if self.foot:
            text += f", nearest in {100 * self.share:.0f} % of frames, {self.distance:.3f} m"
        text += ")"
        if self.reason:
            text += f": {self.reason}"
        if self.partial:
            text += f"; partial: {self.partial}"
        return text


@dataclass(frozen=True, eq=False)
class PlateResult:
    """What was decided for one plate: ``sign`` (+1 kept, -1 negated) and why, the zero
    offset subtracted (``offset`` force [N], OpenSim axes) and why, the fraction of samples
    loaded, the mean angle [deg] of the loaded force to the plate normal, its contacts."""

    index: int
    sign: float
    sign_reason: str
    offset: FloatArray
    zero_reason: str
    loaded_fraction: float
    normal_angle: float
    contacts: tuple[Contact, ...]

    def lines(self) -> list[str]:
        out = [f"plate {self.index}: {self.sign_reason}", f"  zero: {self.zero_reason}",
               f"  loaded {100 * self.loaded_fraction:.1f} % of samples; loaded force "
               f"{self.normal_angle:.1f} deg from the plate normal on average"]
        out += [f"  {c.describe()}" for c in self.contacts] or ["  no contact"]
        return out


@dataclass(frozen=True, eq=False)
class GroundLoads:
    """Ground reactions on the feet: ``feet`` "right"/"left" -> :class:`FootLoads` (OpenSim
    axes, on the analog ``time``), ``loaded`` foot -> (n,) bool, the ``plates``' decisions,
    the ``threshold`` [N]."""

    time: FloatArray
    feet: dict[str, FootLoads]
    loaded: dict[str, BoolArray]
    plates: tuple[PlateResult, ...]
    threshold: float
    notes: tuple[str, ...] = ()

    def loaded_fraction(self, foot: str) -> float:
        m = self.loaded[foot]
        return float(m.mean()) if m.size else 0.0

    def columns(self) -> tuple[list[str], FloatArray]:
        """Labels and (n, 18) values of the loads ``.mot``: per foot ``<p>ground_force_v{x,y,z}``,
        ``<p>ground_force_p{x,y,z}``, ``<p>ground_torque_{x,y,z}`` (``<p>`` from
        :data:`MOT_PREFIX`)."""
        labels: list[str] = []
        cols: list[FloatArray] = []
        for foot in ("right", "left"):
            fl, p = self.feet[foot], MOT_PREFIX[foot]
            labels += [f"{p}ground_force_v{a}" for a in "xyz"]
            labels += [f"{p}ground_force_p{a}" for a in "xyz"]
            labels += [f"{p}ground_torque_{a}" for a in "xyz"]
            cols += [fl.force, fl.point, fl.moment]
        return labels, np.hstack(cols)

    def lines(self) -> list[str]:
        out = [f"force plates (threshold {self.threshold:g} N on the vertical reaction):"]
        for p in self.plates:
            out += ["  " + s for s in p.lines()]
        for foot in ("right", "left"):
            out.append(f"  {foot} foot ({FOOT_BODIES[foot]}): loaded "
                       f"{100 * self.loaded_fraction(foot):.1f} % of the trial")
        out += [f"  note: {n}" for n in self.notes]
        return out


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    """[start, stop) index runs of True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(),
                    strict=True))


def _frame_index(t_a: FloatArray, t_m: FloatArray) -> NDArray[np.int64]:
    """The marker frame nearest each analog sample time."""
    if t_m.size < 2:
        return np.zeros(t_a.shape, np.int64)
    return np.clip(np.rint(np.interp(t_a, t_m, np.arange(t_m.size))), 0,
                   t_m.size - 1).astype(np.int64)


COP_OUTSIDE_M = 0.01
"""[m] a contact whose centre of pressure lies farther outside its plate (median over the
contact) is left unassigned, said so: a plate measures loads on its surface only (wrong moment
channels or units put it elsewhere)."""


def _outside(pts: FloatArray, corners: FloatArray) -> FloatArray:
    """Horizontal distance [m] of points (k, 3) outside the plate (0 inside)."""
    o = corners[0]
    e1, e2 = corners[1] - o, corners[3] - o
    l1, l2 = float(np.linalg.norm(e1)), float(np.linalg.norm(e2))
    a = (pts - o) @ (e1 / l1)
    b = (pts - o) @ (e2 / l2)
    return np.asarray(np.maximum.reduce([np.zeros_like(a), -a, a - l1, -b, b - l2]))


def _hold(points: FloatArray, loaded: BoolArray) -> FloatArray:
    """Forward-fill the rows of ``points`` where ``loaded`` is False (back-fill before the
    first loaded row; zeros if none)."""
    out = points.copy()
    idx = np.flatnonzero(loaded)
    if idx.size == 0:
        return np.zeros_like(points)
    last = np.maximum.accumulate(np.where(loaded, np.arange(loaded.size), -1))
    last[last < 0] = idx[0]
    out[:] = points[last]
    return out


AXES_GAIN = 0.8
AXES_MARGIN_M = 0.02
"""A plate's axes are doubted when another reading of its corners (a quarter turn about its
normal, a half turn about a side) puts the centre of pressure at most ``AXES_GAIN`` times as far
from the nearest foot marker (median over the loaded marker frames), and at least
``AXES_MARGIN_M`` closer."""

_AXES_NAMES = ("as given", "turned 90 deg about the normal", "turned 180 deg about the normal",
               "turned 270 deg about the normal", "flipped about its first side",
               "flipped about its first side and turned 90 deg",
               "flipped about its second side", "flipped about its first side and turned "
               "270 deg")


def _rot(axis: FloatArray, deg: float) -> FloatArray:
    """The rotation matrix of ``deg`` about the unit ``axis``."""
    a = math.radians(deg)
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                  [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(a) * K + (1.0 - math.cos(a)) * (K @ K)


def _cop_distance(F: FloatArray, M: FloatArray, c: FloatArray, nrm: FloatArray,
                  markers: FloatArray) -> float:
    """Median over the samples of the distance [m] from the centre of pressure of ``F``, ``M``
    (k, 3), moments about ``c``, to the nearest of ``markers`` (k, j, 3)."""
    v = F @ nrm
    cop = c + np.cross(nrm, M) / v[:, None]
    d = np.linalg.norm(markers - cop[:, None, :], axis=2)
    d = np.where(np.isfinite(d), d, np.inf).min(axis=1)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else math.nan


def axes_doubt(F: FloatArray, M: FloatArray, c: FloatArray, nrm: FloatArray,
               corners: FloatArray, markers: FloatArray) -> tuple[float, float, str]:
    """How well the plate's axes fit the feet: the median distance [m] of the centre of
    pressure to the nearest foot marker as read, the best distance another reading of the
    corners gives (their order shifted or reversed: the plate's axes turned a quarter turn
    about its normal, or flipped about a side, each re-signed so the load points up) and that
    reading's name. ``F``, ``M`` (k, 3) the loaded samples at marker frames (moments about the
    centre ``c``), ``markers`` (k, j, 3) the feet's markers there."""
    d0 = _cop_distance(F, M, c, nrm, markers)
    e1 = corners[1] - corners[0]
    e1 = e1 - (e1 @ nrm) * nrm
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(nrm, e1)
    best, name = d0, _AXES_NAMES[0]
    for k, (flip, turn) in enumerate(((None, 90.0), (None, 180.0), (None, 270.0),
                                      (e1, 0.0), (e1, 90.0), (e2, 0.0), (e1, 270.0))):
        S = _rot(nrm, turn)
        if flip is not None:
            S = S @ _rot(flip, 180.0)
        Fc, Mc = F @ S, M @ S  # S^T applied to each row
        if float(np.sum(Fc @ nrm)) < 0:
            Fc, Mc = -Fc, -Mc
        d = _cop_distance(Fc, Mc, c, nrm, markers)
        if d < best:
            best, name = d, _AXES_NAMES[k + 1]
    return d0, best, name


MAX_PLATE_TILT_DEG = 30.0
"""Largest angle [deg] between a floor plate's normal and the vertical (+y) after the lab axes:
beyond it the axes are wrong (a z-up lab read with y up), refused."""


def ground_loads(plates: Sequence[ForcePlate], axes: LabAxes, markers: MarkerData, *,
                 body_map: BodyMap | None = None, threshold: float = THRESHOLD_N,
                 sign: str = "auto", zero: str = "auto") -> GroundLoads:
    """The ground reaction on each foot from ``plates`` (lab axes, as read by
    :func:`limb.io.c3d.read_c3d`), with ``markers`` already in OpenSim axes (module doc).

    ``threshold`` [N] on the vertical reaction; ``sign`` "auto" | "reaction" | "load";
    ``zero`` "auto" | "none". Raises :class:`InputError` for bad options,
    :class:`DataFileError` when the plates' sample times differ.
    """
    if not (math.isfinite(threshold) and threshold > 0):
        raise InputError(f"plate threshold = {threshold!r} N must be finite and > 0 "
                         f"(default {THRESHOLD_N:g})")
    if sign not in ("auto", "reaction", "load"):
        raise InputError(f"plate sign {sign!r}; valid are: auto, reaction, load")
    if zero not in ("auto", "none"):
        raise InputError(f"plate zero {zero!r}; valid are: auto, none")
    if not plates:
        raise InputError("ground_loads needs at least one force plate")
    t = plates[0].time
    for fp in plates[1:]:
        if fp.time.shape != t.shape or not np.allclose(fp.time, t):
            raise DataFileError(f"force plates 1 and {fp.index + 1} have different sample times")
    n = t.size
    fi = _frame_index(t, markers.time)
    foot_idx = {s: [markers.names.index(m) for m in foot_markers(markers.names, s, body_map)]
                for s in ("right", "left")}
    notes: list[str] = []
    for s, idx in foot_idx.items():
        if not idx:
            notes.append(f"no {s} foot markers recognised (name patterns or --bodies): no "
                         f"contact can go to the {s} foot")
    P = markers.positions
    results: list[PlateResult] = []
    per_plate: list[tuple[FloatArray, FloatArray, FloatArray, dict[str, BoolArray]]] = []
    for fp in plates:
        k = fp.index + 1
        F = axes.apply(fp.force)
        M = axes.apply(fp.moment)
        corners = axes.apply(fp.corners)
        c = axes.apply(fp.centre)
        nrm = np.cross(corners[1] - corners[0], corners[3] - corners[0])
        nrm /= np.linalg.norm(nrm)
        if nrm[1] < 0:
            nrm = -nrm
        tilt = math.degrees(math.acos(min(1.0, abs(float(nrm[1])))))
        if tilt > MAX_PLATE_TILT_DEG:
            # a floor plate lies flat: its normal is the lab's vertical, which the axes map
            # to +y; 90 deg off is a z-up lab read with y up (--lab-axes)
            raise DataFileError(
                f"force plate {k}: its normal is {tilt:.0f} deg from the vertical (+y) in the "
                "axes given: the lab's vertical axis is not the one mapped to y; give the "
                "lab's axes (--lab-axes, e.g. X=x,Y=z,Z=-y for a z-up lab), or drop it to "
                "detect them")
        # 1. zero offset
        half = 0.5 * float(np.linalg.norm(corners[2] - corners[0]))
        off_f, off_m = np.zeros(3), np.zeros(3)
        zero_reason = "none (as recorded)"
        if zero == "auto":
            away = np.ones(P.shape[0], bool)
            for idx in foot_idx.values():
                if not idx:
                    away[:] = False
                    continue
                rel = P[:, idx] - c
                rel = rel - (rel @ nrm)[..., None] * nrm
                d = np.linalg.norm(rel, axis=2)
                present = np.isfinite(d)
                away &= present.any(axis=1) & np.all(np.where(present, d, np.inf)
                                                     > half + AWAY_M, axis=1)
            sel = away[fi]
            if sel.sum() >= max(10, int(0.05 * fp.rate)):
                off_f = F[sel].mean(axis=0)
                off_m = M[sel].mean(axis=0)
                zero_reason = (f"offset {off_f @ nrm:+.1f} N vertical ({np.linalg.norm(off_f):.1f}"
                               f" N in all) subtracted, the mean over {sel.sum() / fp.rate:.2f} s "
                               f"with both feet > {AWAY_M:g} m away")
            else:
                zero_reason = (f"none: fewer than 0.05 s with both feet's markers present and > "
                               f"{AWAY_M:g} m away")
        F = F - off_f
        M = M - off_m
        # 2. sign and loaded samples
        v = F @ nrm
        vmax = float(np.max(np.abs(v))) if v.size else 0.0
        if vmax < threshold:
            s_auto, why = 1.0, f"never loaded (|vertical force| <= {vmax:.0f} N)"
        else:
            big = np.abs(v) >= 0.5 * vmax
            s_auto = 1.0 if float(v[big].sum()) >= 0 else -1.0
            why = ("its force points up while loaded: ezc3d's values are already the reaction "
                   "on the foot (kept)" if s_auto > 0 else
                   "its force points down while loaded: ezc3d's values are the load on the "
                   "plate (negated to the reaction on the foot)")
        s_val = {"auto": s_auto, "reaction": 1.0, "load": -1.0}[sign]
        if sign != "auto" and s_val != s_auto and vmax >= threshold:
            # the ground pushes a foot up: with the sign given this plate's reaction would
            # pull its foot down while loaded, i.e. never a contact (zero loads, no error)
            other = "reaction" if sign == "load" else "load"
            raise DataFileError(
                f"force plate {k}: plate sign '{sign}' makes its loaded force point down "
                f"({vmax:.0f} N at most), which no ground reaction on a foot does (the foot "
                f"would never be on the plate); drop the plate sign (auto) or give '{other}'")
        if sign != "auto":
            why = f"sign given: '{sign}'"
        F, M = s_val * F, s_val * M
        v = F @ nrm
        loaded = v > threshold
        runs: list[tuple[int, int]] = []
        for a, b in _runs(loaded):
            if runs and (a - runs[-1][1]) < GAP_S * fp.rate:
                runs[-1] = (runs[-1][0], b)
            else:
                runs.append((a, b))
        keep = [(a, b) for a, b in runs if (b - a) >= GAP_S * fp.rate]
        loaded = np.zeros(n, bool)
        for a, b in keep:
            loaded[a:b] = True
        # 3. centre of pressure, free moment
        cop = np.zeros((n, 3))
        T = np.zeros((n, 3))
        vl = np.where(loaded, v, 1.0)
        cop[:] = c + np.cross(nrm, M) / vl[:, None]
        T[:] = M - np.cross(cop - c, F)
        ang = float(np.degrees(np.mean(np.arccos(np.clip(v[loaded] / np.linalg.norm(
            F[loaded], axis=1), -1, 1))))) if loaded.any() else math.nan
        # the plate's axes against the feet (corners listed in another order)
        axes_reason = ""
        all_idx = foot_idx["right"] + foot_idx["left"]
        if loaded.any() and all_idx:
            sel = np.flatnonzero(loaded)
            _, first = np.unique(fi[sel], return_index=True)
            sel = sel[first]
            d0, db, how = axes_doubt(F[sel], M[sel], c, nrm, corners, P[fi[sel]][:, all_idx])
            if db <= AXES_GAIN * d0 and d0 - db >= AXES_MARGIN_M:
                axes_reason = (
                    f"the centre of pressure lies {d0:.3f} m from the nearest foot marker "
                    f"(median), {db:.3f} m with the plate's axes {how}: its "
                    "FORCE_PLATFORM:CORNERS are probably listed in another order, or a "
                    "channel's polarity is reversed; check the plate's parameters")
        # 4. contacts -> feet
        contacts: list[Contact] = []
        masks = {s: np.zeros(n, bool) for s in ("right", "left")}
        for a, b in keep:
            frames = np.unique(fi[a:b])
            best: list[str] = []
            dist: dict[str, list[float]] = {"right": [], "left": []}
            for f in frames:
                i = a + int(np.argmin(np.abs(fi[a:b] - f)))
                ds = {}
                for s_, idx in foot_idx.items():
                    if not idx:
                        continue
                    d = np.linalg.norm(P[f, idx] - cop[i], axis=1)
                    d = d[np.isfinite(d)]
                    if d.size:
                        ds[s_] = float(d.min())
                        dist[s_].append(ds[s_])
                if ds:
                    best.append(min(ds, key=lambda q: ds[q]))
            peak = float(v[a:b].max())
            t0, t1 = float(t[a]), float(t[b - 1])
            if not best:
                contacts.append(Contact(k, t0, t1, "", 0.0, math.nan, peak,
                                        reason="no foot marker present during the contact"))
                continue
            foot = max(("right", "left"), key=best.count)
            share = best.count(foot) / len(best)
            dmed = float(np.median(dist[foot]))
            off = _outside(cop[a:b], corners)
            off_med = float(np.median(off[np.isfinite(off)])) if np.isfinite(off).any() else 0.0
            if off_med > COP_OUTSIDE_M:
                contacts.append(Contact(k, t0, t1, "", share, dmed, peak,
                                        reason=f"the centre of pressure lies {off_med:.2f} m "
                                        f"outside plate {k} (median over the contact): no "
                                        "foot can press there; check the plate's moment "
                                        "channels (their order, N mm or N m) and its "
                                        "calibration"))
                continue
            if axes_reason:
                contacts.append(Contact(k, t0, t1, "", share, dmed, peak, reason=axes_reason))
                continue
            if share < SHARE:
                contacts.append(Contact(k, t0, t1, "", share, dmed, peak,
                                        reason=f"both feet on the plate (the {foot} foot is "
                                        f"nearest in only {100 * share:.0f} % of frames)"))
                continue
            if dmed > NEAR_M:
                contacts.append(Contact(k, t0, t1, "", share, dmed, peak,
                                        reason=f"no foot marker within {NEAR_M:g} m of the "
                                        f"centre of pressure (nearest {dmed:.2f} m)"))
                continue
            partial = ""
            idx = foot_idx[foot]
            worst, who = 0.0, ""
            for f in frames:
                pts = P[f, idx]
                ok = np.all(np.isfinite(pts), axis=1) & ((pts - c) @ nrm < LOW_M)
                if ok.any():
                    out = _outside(pts[ok], corners)
                    j = int(np.argmax(out))
                    if out[j] > worst:
                        worst, who = float(out[j]), markers.names[np.array(idx)[ok][j]]
            if worst > OUTSIDE_M:
                partial = (f"{who} lies {worst:.2f} m outside plate {k} (the plate sees only "
                           "part of this foot's load)")
            masks[foot][a:b] = True
            contacts.append(Contact(k, t0, t1, foot, share, dmed, peak, partial))
        results.append(PlateResult(k, s_val, why, off_f, zero_reason, float(loaded.mean()),
                                   ang, tuple(contacts)))
        per_plate.append((F, cop, T, masks))
    feet: dict[str, FootLoads] = {}
    loaded_feet: dict[str, BoolArray] = {}
    for foot in ("right", "left"):
        cnt = np.sum([m[foot] for _, _, _, m in per_plate], axis=0)
        Ff = np.zeros((n, 3))
        Mo = np.zeros((n, 3))
        cop_f = np.zeros((n, 3))
        T_f = np.zeros((n, 3))
        h = np.zeros(n)
        for F, cop, T, m in per_plate:
            sel = m[foot]
            Ff[sel] += F[sel]
            Mo[sel] += np.cross(cop[sel], F[sel]) + T[sel]
            one = sel & (cnt == 1)
            cop_f[one], T_f[one] = cop[one], T[one]
            h[sel] += cop[sel, 1] / np.maximum(cnt[sel], 1)
        multi = cnt > 1
        if multi.any():
            Fm, Mm, hm = Ff[multi], Mo[multi], h[multi]
            px = (Mm[:, 2] + hm * Fm[:, 0]) / Fm[:, 1]
            pz = (hm * Fm[:, 2] - Mm[:, 0]) / Fm[:, 1]
            pm = np.column_stack([px, hm, pz])
            cop_f[multi] = pm
            T_f[multi] = Mm - np.cross(pm, Fm)
            notes.append(f"the {foot} foot is on two plates at once for "
                         f"{multi.sum() / plates[0].rate:.3f} s: their loads are combined")
        ld = cnt > 0
        cop_f = _hold(cop_f, ld)
        if not ld.any():
            notes.append(f"the {foot} foot is never on a plate: its load is zero (and its "
                         "point of application the origin)")
        for arr in (Ff, cop_f, T_f):
            arr.setflags(write=False)
        p = MOT_PREFIX[foot]
        cols = tuple([f"{p}ground_force_v{a}" for a in "xyz"] + [f"{p}ground_force_p{a}"
                                                                  for a in "xyz"]
                     + [f"{p}ground_torque_{a}" for a in "xyz"])
        feet[foot] = FootLoads(t, Ff, cop_f, T_f, FOOT_BODIES[foot], cols,
                               f"ground reaction on the {foot} foot from the force plates")
        loaded_feet[foot] = ld
    unassigned = [c for r in results for c in r.contacts if not c.foot]
    if unassigned:
        notes.append(f"{len(unassigned)} contact(s) went to no foot and are left out of the "
                     "loads: " + "; ".join(c.describe() for c in unassigned))
    return GroundLoads(t, feet, loaded_feet, tuple(results), float(threshold), tuple(notes))
