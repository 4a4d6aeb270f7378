"""Static torque–twist records: the compliance law fitted to (twist, torque) directly, no replay.

A ``torque_twist`` experiment with ``static = true`` is a record of the
flexspline's twist and torque with the gimbal held.  The twist is the
``twist`` column, or ``motor_angle``/N − ``gimbal_angle`` (``gimbal_angle``
taken as 0 where a locked gimbal logs none); the torque is the in-line
sensor's ``flexspline_torque`` (``torque_source = "sensor"``) or
``K_t·i_q·N`` (``"motor_current"``, K_t and N from the prior, stated in the
output; the mesh friction then counts as torque).

1. The record is read and checked (:func:`load_static_record`): times
   strictly increasing and uniform within 1 % (or ``resample = true``: linear
   interpolation onto a uniform grid at the median step; the grid's samples
   inside a gap of more than :data:`MAX_GAP_STEPS` steps are interpolated,
   not measured, and left out of the fit), a value in every row of the
   columns used (with ``resample = true`` a row without one, empty or
   ``nan``, is left out and counted), units plausible against the prior
   (an angle in degrees, a current in mA, a torque in N·mm; a sensor torque
   beyond what the prior's motor can give is a load from outside, with a
   warning), and the torque rising with the twist.
2. The branch of each sample (loading +1, unloading −1) is the direction in
   which the twist last moved by more than a few times its noise (a play
   operator of that half-width, :func:`play`); samples where the torque has
   already turned (from its extremum on, :func:`turned`) and the twist not yet (the vertical part of a loop at a
   load reversal, which a law twist → torque does not describe), and those
   before the twist first moves, are left out of every fit alike and counted.
3. Each law of :data:`LAWS` is fitted by least squares (trust-region
   reflective within its bounds) with the constant ``offsets`` as nuisance
   parameters; the covariance comes from the residuals themselves
   (:func:`sgcmg.analysis.fitting.noise_model`: each record's noise variance
   on n − leverage degrees of freedom, an autoregressive correlation in a
   sandwich, the Student quantile at the effective sample size).  With
   ``[consider]`` (K_t or N of a motor-current torque) the estimates' move
   per relative error of K_t·N gives each key's part of the total interval.
4. ``compare_laws``: every law on the same samples, ranked by BIC
   (``n·ln(RSS/n) + k·ln n``, k the law's parameters and the offsets); AIC
   alongside (``n·ln(RSS/n) + 2k``).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from ..._jit import law
from ...analysis.fitting import correlation, noise_model, select_identifiable
from ...models.harmonic_drive import dahl_hysteresis_path, flexspline_torque, three_slope_torque
from ...params import ParameterError, Params, with_overrides
from ...params.overrides import suggest
from ...params.schema import COMPLIANCE_LAW_KEYS, HarmonicDriveParams, field_info
from ...sim.records import read_columns
from .estimation import Z95
from .records import MAX_GAP_STEPS, PLAUSIBLE_FACTOR, check_time, in_gaps, resample_note
from .spec import ExperimentSpec, IdentifySpec

__all__ = ["Law", "LAWS", "StaticRecord", "StaticResult", "load_static_record", "play", "fit_law",
           "identify_static", "MAX_GAP_STEPS", "DEGREE_RATIO", "BRANCH_NOISE_FACTOR"]

#: A twist this many times larger than the largest torque over the prior's K1 (plus 10 arcmin of lost motion)
#: is taken for a twist in degrees (57.3 times too large).
DEGREE_RATIO = 15.0
#: Half-width of the play operator that decides the branch, in units of the signal's noise (1 sigma, from the
#: rows as recorded): the difference of two noisy samples passes 8 sigma with odds below 1e-8.
BRANCH_NOISE_FACTOR = 8.0
#: Window (samples) of the quadratic Savitzky–Golay smoothing of the twist whose steps drive the Dahl law: its
#: noise, fed to a rate-independent law, would pull the hysteretic torque off its saturation at each jitter.
SMOOTH_SAMPLES = 21
#: Fewest samples a static record needs on each branch.
MIN_BRANCH_SAMPLES = 20
#: A static record's sensor torque up to this many times what the prior's motor can put through the gear is a load
#: from outside the servo (a lever, a dynamometer), fitted with a warning; beyond it, a torque in N·mm (1000 times).
EXTERNAL_LOAD_FACTOR = 10.0
#: A loop whose loading branch lies, at the same twist, more than this many torque noises (1 sigma) below its
#: unloading branch runs the wrong way: energy would come out of the gear, which every law's loop forbids and a
#: delay of the torque behind the twist gives.  The branches' gap has its own spread of 2σ/√n, far below; the
#: margin is for a drift, which moves the two branches apart by its rate times half a cycle.
REVERSED_LOOP_GAP = 1.0
#: A key whose standard error, with the others free, exceeds this many times its scale (its start) is one the
#: records do not see, and is held.
UNSEEN_SE = 1e6
#: Degree of the curve both branches share in that comparison.
LOOP_DEGREE = 7
#: Lost motion allowed for in the degree check, rad (10 arcmin).
_LOST_MOTION = 10.0 / 60.0 * math.pi / 180.0



@law
def _seed_along(twist, branch, k1, k_st, alpha, out):
    """:func:`~sgcmg.models.harmonic_drive.flexspline_torque` at each sample (a compiled loop: the fit calls it
    thousands of times on thousands of samples), the branch (±1) as the sign."""
    for i in range(twist.size):
        out[i] = flexspline_torque(twist[i], branch[i], k1, k_st, alpha, 1.0)
    return out


@law
def _three_slope_along(twist, branch, k1, k2, k3, t1, t2, loss, out):
    """:func:`~sgcmg.models.harmonic_drive.three_slope_torque` at each sample (compiled loop)."""
    for i in range(twist.size):
        out[i] = three_slope_torque(twist[i], branch[i], k1, k2, k3, t1, t2, loss)
    return out


def _noise_sigma(t: np.ndarray, x: np.ndarray) -> float:
    """1-sigma of the white noise on a smooth signal sampled at times t (s), any spacing.

    Each sample less the straight line through its neighbours, ``e_k = x_k − (a·x_{k−1} + b·x_{k+1})``
    (a + b = 1 by the times), has variance σ²·(1 + a² + b²) from white noise and almost nothing from a
    smooth signal; 1.4826·median|e_k|/√(1 + a² + b²) estimates σ (a robust normal sigma).
    """
    if x.size < 3:
        return 0.0
    h0, h1 = t[1:-1] - t[:-2], t[2:] - t[1:-1]
    a, b = h1 / (h0 + h1), h0 / (h0 + h1)
    e = x[1:-1] - (a * x[:-2] + b * x[2:])
    return float(1.4826 * np.median(np.abs(e) / np.sqrt(1.0 + a * a + b * b)))


def turned(direction: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The direction of x (±1) from each turning point on: :func:`play`'s direction moved back from where
    the play noticed a reversal to the extremum of x before it (0 before the first move)."""
    out = direction.copy()
    change = np.flatnonzero(np.diff(direction) != 0) + 1
    prev = 0
    for k in change:
        if direction[k - 1] == 0:
            prev = k
            continue
        seg = x[prev:k]
        e = prev + int(np.argmax(seg) if direction[k - 1] > 0 else np.argmin(seg))
        out[e:k] = direction[k]
        prev = k
    return out


def play(x: np.ndarray, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """The play (backlash) operator of half-width b on x, and the direction it last moved in.

    ``p_k = min(max(p_{k−1}, x_k − b), x_k + b)``, p_0 = x_0; the direction is +1 or −1 from the first
    move on (0 before it), so noise smaller than b changes neither.  Returns ``(p, direction)``, float[n] each.
    """
    x = np.asarray(x, dtype=float)
    p = np.empty_like(x)
    d = np.zeros_like(x)
    cur, s = x[0], 0.0
    for k, v in enumerate(x):
        nxt = min(max(cur, v - half_width), v + half_width)
        if nxt > cur:
            s = 1.0
        elif nxt < cur:
            s = -1.0
        cur = nxt
        p[k], d[k] = cur, s
    return p, d


@dataclass(frozen=True)
class Law:
    """A compliance law as a static fit sees it.

    Attributes
    ----------
    name : str
        As ``harmonic_drive.compliance_model`` names it.
    keys : tuple of (key, unit, symbol)
    formula : str
    lower, upper : tuple of float
        Bounds of each key (SI).
    """

    name: str
    keys: tuple
    formula: str
    lower: tuple
    upper: tuple

    def torque(self, v: np.ndarray, twist: np.ndarray, branch: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """The law's torque (N·m) at each sample: twist (rad), branch (±1), the denoised twist's steps (rad)."""
        out = np.empty(twist.size)
        if self.name == "seed":
            return _seed_along(twist, branch, v[0], v[1], v[2], out)
        if self.name == "three_slope":
            return _three_slope_along(twist, branch, v[0], v[1], v[2], v[3], v[4], v[5], out)
        z = dahl_hysteresis_path(steps, 0.0, v[1], v[2], out)
        return v[0] * twist + z

    def start(self, twist: np.ndarray, torque: np.ndarray, branch: np.ndarray) -> list[list[float]]:
        """Starting values (one list per start) from the record's regression slope and loop height."""
        A = np.column_stack([twist, np.ones_like(twist)])
        k = max(float(np.linalg.lstsq(A, torque, rcond=None)[0][0]), 1e-6)
        half = max(float(np.mean(branch * (torque - k * twist))), 1e-9)   # half the loop's height, N·m
        t_max = float(np.max(np.abs(torque)))
        span = float(np.ptp(twist))
        if self.name == "seed":
            a = float(np.mean(np.sqrt(np.abs(twist))))
            return [[k, half / max(a, 1e-12), 0.5]]
        if self.name == "three_slope":
            return [[0.7 * k, k, 1.2 * k, f1 * t_max, f2 * t_max, 2.0 * half / k]
                    for f1, f2 in ((0.15, 0.5), (0.3, 0.65), (0.45, 0.8))]
        return [[k, half, half / max(0.05 * span, 1e-12)], [k, half, half / max(0.01 * span, 1e-12)]]

    def typical(self, twist: np.ndarray, torque: np.ndarray) -> list[float]:
        """Each key's typical size on this record, whatever its loop shows (the scale of a key that ends near 0):
        a stiffness of the largest torque over the twist's range, breakpoints at that torque, a loop 1 % of the
        torque's or the twist's range."""
        t_max = max(float(np.max(np.abs(torque))), 1e-12)
        span = max(float(np.ptp(twist)), 1e-12)
        k = t_max / span
        if self.name == "seed":
            return [k, 0.01 * t_max / math.sqrt(span), 0.5]
        if self.name == "three_slope":
            return [k, k, k, t_max, t_max, 0.01 * span]
        return [k, 0.01 * t_max, k]


def _law_keys(name: str) -> tuple:
    """(key, unit, symbol) of each of the law's keys (:data:`~sgcmg.params.schema.COMPLIANCE_LAW_KEYS`)."""
    out = []
    for key in COMPLIANCE_LAW_KEYS[name]:
        info = field_info(HarmonicDriveParams, key.split(".", 1)[1])
        out.append((key, info.unit, info.symbol))
    return tuple(out)


LAWS: dict[str, Law] = {
    "seed": Law("seed", _law_keys("seed"), "T = K1·Δθ + K_st·|Δθ|^α·sign(Δθ̇)", (1e-3, 0.0, 0.05), (1e9, 1e8, 1.0)),
    "three_slope": Law("three_slope", _law_keys("three_slope"),
                       "T = f(Δθ + H_L/2·sign(Δθ̇)), f piecewise linear: K1 to T1, K2 to T2, K3 beyond",
                       (1e-3, 1e-3, 1e-3, 1e-9, 1e-9, 0.0), (1e9, 1e9, 1e9, 1e6, 1e6, 0.1)),
    "dahl": Law("dahl", _law_keys("dahl"), "T = K·Δθ + z, dz/dΔθ = σ·(1 − z·sign(dΔθ)/T_h)",
                (1e-3, 1e-9, 1e-3), (1e9, 1e6, 1e12)),
}


@dataclass
class StaticRecord:
    """A checked static record: twist and torque on a uniform grid, and what was read to get them.

    Attributes
    ----------
    label : str
    t : float[n]
        Times from the first row, s.
    twist : float[n]
        Δθ, rad (output side).
    torque : float[n]
        Flexspline torque, N·m (output side).
    branch : float[n]
        +1 loading, −1 unloading (:func:`play` on the twist).
    steps : float[n]
        Steps of the smoothed twist (:data:`SMOOTH_SAMPLES`), rad; the Dahl law's path.
    used : bool[n]
        Samples the fits use (not in a reversal's transition).
    current : float[n] or None
        ``i_q`` (A) when the torque is the motor's.
    torque_per_amp : float
        K_t·N (N·m/A) for ``motor_current``, else 1.
    info : dict
        What fit.json states: the torque source, the twist's columns, the resampling, the branch detection.
    """

    label: str
    t: np.ndarray
    twist: np.ndarray
    torque: np.ndarray
    branch: np.ndarray
    steps: np.ndarray
    used: np.ndarray
    current: np.ndarray | None
    torque_per_amp: float
    info: dict


def _columns_used(cols, exp: ExperimentSpec, path: Path) -> tuple[list, str]:
    """The columns a static record's twist is computed from, and its torque column; refused where absent."""
    if "twist" in cols.data:
        names = ["twist"]
    elif "motor_angle" in cols.data:
        names = ["motor_angle"] + (["gimbal_angle"] if "gimbal_angle" in cols.data else [])
        if "gimbal_angle" not in cols.data and not exp.locked_gimbal:
            raise ParameterError(f"{path}: no 'gimbal_angle' column and locked_gimbal = false; the twist is "
                                 f"motor_angle/N − gimbal_angle: give gimbal_angle, or a 'twist' column")
    else:
        raise ParameterError(f"{path}: no 'twist' column and no 'motor_angle'{suggest('twist', cols.names)}; a static "
                             f"torque_twist record needs 'twist' (rad) or 'motor_angle' (rad, motor side) with "
                             f"'gimbal_angle' (rad); its columns: {', '.join(cols.names)}")
    source = exp.torque_source
    torque_col = "flexspline_torque" if source == "sensor" else "i_q"
    if torque_col not in cols.data:
        raise ParameterError(f"{path}: no '{torque_col}' column{suggest(torque_col, cols.names)}; torque_source = "
                             f"\"{source}\" reads {'flexspline_torque (N·m)' if source == 'sensor' else 'i_q (A)'}; "
                             f"allowed: torque_source = \"sensor\" (flexspline_torque) or \"motor_current\" (i_q); "
                             f"its columns: {', '.join(cols.names)}")
    return names, torque_col


def _without_missing(cols, names, path: Path, resample: bool):
    """The rows with a value (not empty, not nan) in every column of ``names``; rows without one are left out
    where ``resample`` (the grid then interpolates across them, a long run of them being a gap), refused naming
    the line and the option otherwise.  Returns (the columns, None or what was left out)."""
    bad = ~np.all([np.isfinite(cols.data[n]) for n in names], axis=0)
    if "t" not in cols.data or not bad.any():
        return cols, None
    k = int(np.flatnonzero(bad)[0])
    column = next(n for n in names if not np.isfinite(cols.data[n][k]))
    line = int(cols.lines[k])
    if not resample:
        raise ParameterError(f"{path}: line {line}: '{column}' is empty (or nan); a static fit needs the twist and "
                             f"the torque in every row: fill the value, remove the row, or set resample = true in the "
                             f"experiment to leave rows without a value out")
    keep = ~bad
    return (replace(cols, data={n: v[keep] for n, v in cols.data.items()}, lines=cols.lines[keep]),
            {"rows": int(bad.sum()), "line": line, "column": column})


def _resample(t: np.ndarray, data: dict, fs: float) -> tuple[np.ndarray, dict, np.ndarray, dict]:
    """The columns interpolated linearly onto a uniform grid at the median step 1/fs; returns (grid, columns,
    whether each grid sample lies inside a gap of more than :data:`MAX_GAP_STEPS` steps, the note)."""
    dt = 1.0 / fs
    grid = t[0] + np.arange(int(math.floor((t[-1] - t[0]) * fs + 1e-9)) + 1) * dt
    out = {n: np.interp(grid, t, v) for n, v in data.items()}
    in_gap, gaps = in_gaps(t, grid, dt)
    note = resample_note(t, grid, in_gap, gaps, "linear interpolation",
                         "their {n} interpolated samples left out of the fit")
    return grid, out, in_gap, note


def _merge_repeated(cols):
    """Rows logged at one time (a timestamp coarser than the sampling) merged into their mean, where the times
    never go back; returns (the columns, how many rows were merged away, the file line of the first repeat)."""
    step = np.diff(cols.data["t"])
    if not np.any(step == 0.0) or np.any(step < 0.0) or np.any(np.isnan(step)):
        return cols, 0, None
    start = np.flatnonzero(np.r_[True, step != 0.0])
    counts = np.diff(np.r_[start, step.size + 1])
    data = {n: np.add.reduceat(v, start) / counts for n, v in cols.data.items()}
    first = int(cols.lines[int(np.flatnonzero(step == 0.0)[0]) + 1])
    return replace(cols, data=data, lines=cols.lines[start]), int(step.size + 1 - start.size), first


def load_static_record(exp: ExperimentSpec, p: Params) -> StaticRecord:
    """Read and check a static torque–twist record against the prior ``p`` (with the experiment's ``set``).

    Raises
    ------
    ParameterError
        One line naming the file, the line or the column, and what is allowed.
    """
    path = Path(exp.file)
    source = exp.torque_source
    cols = read_columns(path, nan_missing=True)
    names, torque_col = _columns_used(cols, exp, path)
    unused = [n for n in cols.names if n not in ("t", *names, torque_col)]
    if unused:
        warnings.warn(f"{path}: column(s) {', '.join(repr(n) for n in unused)} not used by a static fit (it reads t, "
                      f"{', '.join(names)} and {torque_col}); left out", stacklevel=2)
    cols, missing = _without_missing(cols, (*names, torque_col), path, exp.resample)
    cols, merged, first_repeat = _merge_repeated(cols)
    if merged and not exp.resample:
        raise ParameterError(f"{path}: line {first_repeat}: t repeats the previous row's time; set resample = true "
                             f"in the experiment to merge rows logged at one time into their mean")
    t, fs, jitter = check_time(cols, path, exp.resample)
    lines = np.asarray(cols.lines)
    d = p.derived()
    data = {n: cols.data[n] for n in (*names, torque_col)}
    raw = _twist_torque(data, d, source)
    tw_noise, tq_noise = _noise_sigma(t, raw[0]), _noise_sigma(t, raw[1])
    resample, in_gap = None, np.zeros(t.size, dtype=bool)
    if jitter:
        t, data, in_gap, resample = _resample(t, data, fs)
        lines = None
    if missing:
        resample = resample or {"note": "t uniform without the rows left out: not resampled"}
        resample.update(missing_rows=missing["rows"], first_missing_line=missing["line"])
        resample["note"] += (f"; {missing['rows']} row(s) without a value in a column used (the first at line "
                             f"{missing['line']}, '{missing['column']}') left out")
    if merged:
        resample = resample or {"note": "t uniform after the merge: not resampled"}
        resample.update(merged_rows=merged, first_repeat_line=first_repeat)
        resample["note"] += (f"; {merged} row(s) logged at the time of the row before (the first at line "
                             f"{first_repeat}) merged into the mean of their time's rows")
    twist, torque = _twist_torque(data, d, source)
    if source == "sensor":
        current, per_amp = None, 1.0
        k = int(np.argmax(np.abs(torque)))
        t_max = d.torque_constant * d.current_limit * d.ratio
        if abs(torque[k]) > EXTERNAL_LOAD_FACTOR * t_max:
            raise ParameterError(f"{path}: {_row(lines, k, t)}: flexspline_torque = {torque[k]:.6g} N·m is "
                                 f"{abs(torque[k]) / t_max:.3g} times what the motor can put through the gear "
                                 f"(N·K_t·current limit = {t_max:.4g} N·m); is it in N·mm? expected N·m")
        if abs(torque[k]) > PLAUSIBLE_FACTOR * t_max:
            warnings.warn(f"{path}: {_row(lines, k, t)}: flexspline_torque = {torque[k]:.6g} N·m is more than the "
                          f"prior's motor can put through the gear (N·K_t·current limit = {t_max:.4g} N·m): fitted "
                          f"as N·m, a load from outside the servo (if it is in N·mm, divide by 1000)", stacklevel=2)
    else:
        current = data["i_q"]
        k = int(np.argmax(np.abs(current)))
        if abs(current[k]) > PLAUSIBLE_FACTOR * d.current_limit:
            raise ParameterError(f"{path}: {_row(lines, k, t)}: i_q = {current[k]:.6g} A is beyond "
                                 f"{PLAUSIBLE_FACTOR:g} times the current limit {d.current_limit:.4g} A "
                                 f"(motor.current_limit); is it in mA? expected A")
        per_amp = d.torque_constant * d.ratio
    t_abs = float(np.max(np.abs(torque)))
    expected = t_abs / p.harmonic_drive.stiffness + _LOST_MOTION
    k = int(np.argmax(np.abs(twist)))
    if abs(twist[k]) > DEGREE_RATIO * expected:
        what = "twist" if "twist" in data else "motor_angle' or 'gimbal_angle"
        raise ParameterError(f"{path}: {_row(lines, k, t)}: the twist reaches {twist[k]:.6g} rad, "
                             f"{abs(twist[k]) / expected:.3g} times what the largest torque {t_abs:.4g} N·m gives "
                             f"with the prior's K1 = {p.harmonic_drive.stiffness:.4g} N·m/rad; is '{what}' in "
                             f"degrees? expected rad")
    tw_c, tq_c = twist - twist.mean(), torque - torque.mean()
    slope = float(tw_c @ tq_c / (tw_c @ tw_c)) if tw_c @ tw_c > 0 else 0.0
    if slope <= 0.0:
        raise ParameterError(f"{path}: column '{torque_col}' falls as the twist rises (slope {slope:.4g} N·m/rad over "
                             f"the record); torque and twist must have one sign (twist = motor_angle/N − "
                             f"gimbal_angle, torque positive when it twists the flexspline positively): the sign of "
                             f"the torque or of an angle is reversed")
    b_tw = max(BRANCH_NOISE_FACTOR * tw_noise, 1e-4 * float(np.ptp(twist)))
    b_tq = max(BRANCH_NOISE_FACTOR * tq_noise, 1e-4 * float(np.ptp(torque)))
    _, branch = play(twist, b_tw)
    t_dir = turned(play(torque, b_tq)[1], torque)
    used = (branch == t_dir) & (branch != 0.0) & ~in_gap
    smooth = savgol_filter(twist, SMOOTH_SAMPLES, 2) if twist.size > SMOOTH_SAMPLES else twist
    steps = np.diff(smooth, prepend=smooth[0])
    for s, name in ((1.0, "loading (twist rising)"), (-1.0, "unloading (twist falling)")):
        if int(np.sum(used & (branch == s))) < MIN_BRANCH_SAMPLES:
            raise ParameterError(f"{path}: fewer than {MIN_BRANCH_SAMPLES} samples on the {name} branch; a static "
                                 f"record needs the torque cycled up and down (both branches)")
    torque_rate = savgol_filter(torque, SMOOTH_SAMPLES, 2, deriv=1, delta=1.0 / fs) if torque.size > SMOOTH_SAMPLES \
        else np.gradient(torque, 1.0 / fs)
    loop = _loop_height(twist, torque, branch, used, torque_rate, tq_noise)
    info = {"torque_source": {"source": source, "column": torque_col}, "twist_from": names, "loop": loop,
            "samples": int(t.size), "samples_used": int(used.sum()),
            "left_out_reversals": int((~used & ~in_gap).sum()), "left_out_in_gaps": int(in_gap.sum()),
            "left_out_missing_rows": missing["rows"] if missing else 0,
            "branch": {"twist_half_width_rad": b_tw, "torque_half_width_n_m": b_tq,
                       "twist_noise_rad": tw_noise, "torque_noise_n_m": tq_noise,
                       "rule": "the branch is the direction the twist last moved by more than the half-width; "
                               "samples from a torque extremum until the twist follows are left out"},
            "resample": resample, "locked_gimbal": exp.locked_gimbal, "sample_rate_hz": fs}
    if source == "motor_current":
        info["torque_source"].update({"torque_constant_n_m_per_a": d.torque_constant, "ratio": d.ratio,
                                      "formula": "T = K_t·i_q·N (output side), K_t and N of the prior",
                                      "note": "the mesh friction and the motor's own losses count as flexspline "
                                              "torque"})
    return StaticRecord(exp.label, t - t[0], twist, torque, branch, steps, used, current, per_amp, info)


def _loop_height(twist, torque, branch, used, torque_rate, noise: float) -> dict:
    """The loop's half-height (N·m): the coefficient h of the branch (±1) in T = P(Δθ) + h·branch over the fitted
    samples, P a polynomial of degree :data:`LOOP_DEGREE` both branches share (the curve, whatever its law), h
    positive for a gear that dissipates; and the delay (s) of the torque behind the twist that would give it,
    |h| over the mean |dT/dt| (``torque_rate``, N·m/s)."""
    x = (twist[used] - twist[used].mean()) / max(float(np.ptp(twist[used])), 1e-300)
    A = np.column_stack([x ** k for k in range(LOOP_DEGREE + 1)] + [branch[used]])
    half = float(np.linalg.lstsq(A, torque[used], rcond=None)[0][-1])
    rate = float(np.mean(np.abs(torque_rate[used])))
    return {"half_height_n_m": half, "reversed": bool(2.0 * half < -REVERSED_LOOP_GAP * noise),
            "delay_s": abs(half) / rate if rate > 0 else math.inf,
            "rule": f"h of T = P(twist) + h·branch, P of degree {LOOP_DEGREE} shared by both branches; reversed "
                    f"where 2h is below −{REVERSED_LOOP_GAP:g} torque noise"}


def _loop_warning(rec: StaticRecord) -> str | None:
    """The diagnostic of a loop that runs the wrong way (None where it does not)."""
    loop, noise = rec.info["loop"], rec.info["branch"]["torque_noise_n_m"]
    if not loop["reversed"]:
        return None
    return (f"{rec.label}: the torque–twist loop runs the wrong way: on loading the torque lies "
            f"{-2 * loop['half_height_n_m']:.3g} N·m below its unloading branch at the same twist (torque noise "
            f"{noise:.3g} N·m), so energy would come out of the gear.  A delay of about {loop['delay_s']:.3g} s of "
            f"the torque behind the twist gives it (two loggers, a sensor's filter): align the channels' times")


def _twist_torque(data: dict, d, source: str) -> tuple[np.ndarray, np.ndarray]:
    """Twist (rad) and torque (N·m) of a record's columns: ``twist`` or ``motor_angle``/N − ``gimbal_angle``;
    ``flexspline_torque`` or K_t·i_q·N."""
    twist = data["twist"] if "twist" in data else data["motor_angle"] / d.ratio - data.get("gimbal_angle", 0.0)
    torque = data["flexspline_torque"] if source == "sensor" else d.torque_constant * d.ratio * data["i_q"]
    return twist, torque


def _row(lines, k: int, t: np.ndarray) -> str:
    return f"line {lines[k]}" if lines is not None else f"t = {t[k]:.6g} s (resampled)"


@dataclass
class LawFit:
    """One law fitted to the static records: estimates, covariance, residuals, criteria."""

    law: Law
    names: list
    units: list
    estimate: np.ndarray
    cov: np.ndarray
    quantile: float
    dof: float
    residual: list
    rss: float
    n: int
    converged: bool
    message: str
    nfev: int
    noise: list = field(default_factory=list)
    free: np.ndarray = None
    dropped: dict = field(default_factory=dict)
    #: Each estimate's move per unit relative error of the motor-current torque's K_t·N (zeros without such records).
    current_shift: np.ndarray = None

    @property
    def k(self) -> int:
        """Parameters fitted (the law's and the offsets these records determine)."""
        return int(np.sum(self.free))

    @property
    def aic(self) -> float:
        """Akaike's criterion n·ln(RSS/n) + 2k (Gaussian residuals, variance profiled out)."""
        return self.n * math.log(self.rss / self.n) + 2.0 * self.k

    @property
    def bic(self) -> float:
        """Schwarz's criterion n·ln(RSS/n) + k·ln n; the laws are ranked by it."""
        return self.n * math.log(self.rss / self.n) + self.k * math.log(self.n)

    def entries(self) -> dict:
        """``{key: {estimate, std_error, ci95, unit}}`` in each key's unit; a held key has ``held`` (why) and no
        interval.  The interval is clipped to the law's bounds; an estimate on a bound (within a thousandth of
        its standard error) has ``at_bound`` ("lower" or "upper"): the records show none of the key's effect
        beyond it, and the clipped interval is then one-sided at 97.5 %."""
        se = np.sqrt(np.clip(np.diag(self.cov), 0.0, None))
        nl = len(self.law.keys)
        lower = [*self.law.lower, *[-math.inf] * (len(self.names) - nl)]
        upper = [*self.law.upper, *[math.inf] * (len(self.names) - nl)]
        out = {}
        for name, unit, v, s, f, lo, hi in zip(self.names, self.units, self.estimate, se, self.free, lower, upper):
            if not f:
                out[name] = {"estimate": float(v), "std_error": None, "ci95": None, "unit": unit,
                             "held": _held_reason(self.dropped[name])}
                continue
            out[name] = {"estimate": float(v), "std_error": float(s), "unit": unit,
                         "ci95": [float(max(v - self.quantile * s, lo)), float(min(v + self.quantile * s, hi))]}
            side = "lower" if v - lo <= 1e-3 * s else "upper" if hi - v <= 1e-3 * s else None
            if side:
                out[name]["at_bound"] = side
        return out


def _bound_note(entry: dict, law: Law, key: str) -> str:
    i = [k[0] for k in law.keys].index(key)
    bound = law.lower[i] if entry["at_bound"] == "lower" else law.upper[i]
    unit = "" if entry["unit"] in ("", "-") else f" {entry['unit']}"
    return (f"at the {law.name} law's {entry['at_bound']} bound {bound:g}{unit}: the records show none of "
            f"its effect beyond it; its interval is clipped there (one-sided, 97.5 %)")


def _held_reason(entry: dict) -> str:
    if entry["reason"] == "confounded":
        return (f"confounded with {', '.join(entry['with'])}: {100 * (1 - entry['sine']):.1f} % of its effect on "
                f"these records is theirs; held (an offset at 0)")
    return "these records do not depend on it; held"


def _offset_names(records: list, offsets: dict) -> list:
    out = []
    for rec in records:
        for name in offsets.get(rec.label, ()):
            out.append((rec.label, name, "rad" if name == "twist" else "A" if name == "i_q" else "N·m"))
    return out


def fit_law(law: Law, records: list, offsets: dict) -> LawFit:
    """Fit ``law`` to the static records jointly, with each record's ``offsets`` (names) as nuisance keys.

    The model of record r: ``T_r − c_T = law(Δθ_r − c_θ)`` over its used samples, each record's residual
    scaled by its torque noise; covariance by :func:`sgcmg.analysis.fitting.noise_model`, one group per record.
    """
    off = _offset_names(records, offsets)
    nl = len(law.keys)
    scale_off = []
    for label, name, _ in off:
        rec = next(r for r in records if r.label == label)
        scale_off.append(max(0.01 * float(np.ptp(rec.twist if name == "twist" else
                                                  rec.current if name == "i_q" else rec.torque)), 1e-12))
    w = [1.0 / max(r.info["branch"]["torque_noise_n_m"], 1e-6 * float(np.ptp(r.torque))) for r in records]

    def residual(v, current_gain=1.0):
        """Weighted residuals; ``current_gain`` scales the torque K_t·i_q·N of the motor-current records."""
        out = []
        for rec, wr in zip(records, w):
            gain = current_gain if rec.current is not None else 1.0
            c_tw = c_tq = 0.0
            for (label, name, _), x in zip(off, v[nl:]):
                if label == rec.label:
                    if name == "twist":
                        c_tw = x
                    else:
                        c_tq = x * (gain * rec.torque_per_amp if name == "i_q" else 1.0)
            model = law.torque(v[:nl], rec.twist - c_tw, rec.branch, rec.steps)
            out.append(wr * (gain * rec.torque - c_tq - model)[rec.used])
        return np.concatenate(out)

    lo = np.array([*law.lower, *[-math.inf] * len(off)])
    hi = np.array([*law.upper, *[math.inf] * len(off)])
    names = [k[0] for k in law.keys] + [f"offset.{name}@{label}" for label, name, _ in off]
    groups, i = [], 0
    for rec in records:
        n = int(rec.used.sum())
        groups.append(slice(i, i + n))
        i += n
    starts = law.start(np.concatenate([r.twist for r in records]), np.concatenate([r.torque for r in records]),
                       np.concatenate([r.branch for r in records]))
    free = np.ones(len(names), dtype=bool)
    dropped: dict = {}
    # Each law key's scale: its starts' or its typical size, whichever is larger; a later start at an estimate
    # near a bound of 0, or a first start from a loop that shows nothing, would scale the key to nothing.
    law_scale = np.maximum(np.max(np.abs(np.array(starts, dtype=float)), axis=0),
                           law.typical(np.concatenate([r.twist for r in records]),
                                       np.concatenate([r.torque for r in records])))
    for _ in range(2):
        best = None
        for start in starts:
            full = np.clip(np.array([*start, *[0.0] * len(off)]), lo, hi)
            scale = np.array([*np.maximum(np.abs(start), law_scale), *scale_off])
            if best is not None:
                full[~free] = best[2][~free]

            def res_free(u, full=full, scale=scale):
                v = full.copy()
                v[free] = u * scale[free]
                return residual(v)
            sol = least_squares(res_free, full[free] / scale[free], bounds=(lo[free] / scale[free],
                                                                          hi[free] / scale[free]),
                                method="trf", xtol=1e-10, ftol=1e-10, max_nfev=400)
            v = full.copy()
            v[free] = sol.x * scale[free]
            if best is None or sol.cost < best[0].cost:
                best = (sol, scale, v)
        sol, scale, v = best
        J = _jacobian(residual, v, scale)
        # Keys these records cannot tell apart (a twist offset and a torque offset under a law linear in the
        # twist): the later one, in the order law keys then offsets, is held (an offset at 0); and keys they do
        # not see (α where K_st ends at 0).
        kept, newly = select_identifiable(J[:, free], [n for n, f in zip(names, free) if f],
                                          undetermined_se=UNSEEN_SE)
        if not newly:
            break
        for name in newly:
            j = names.index(name)
            free[j] = False
            if j >= nl:
                v[j] = 0.0
            dropped[name] = newly[name]
        starts = [list(v[:nl])]
        scale_off = list(scale[nl:])
    r = residual(v)
    J = _jacobian(residual, v, scale)[:, free]
    nm = noise_model(J, r, groups)
    # The estimates' move per unit relative error of K_t·N (linearised: J·du = −∂r/∂gain; r is linear in the gain).
    current_shift = np.zeros(len(names))
    if any(rec.current is not None for rec in records):
        dr = residual(v, 1.5) - residual(v, 0.5)
        current_shift[free] = -np.linalg.lstsq(J, dr, rcond=None)[0] * scale[free]
    cov = np.zeros((len(names), len(names)))
    cov[np.ix_(free, free)] = nm.covariance * np.outer(scale[free], scale[free])
    res = [r[g] / wr for g, wr in zip(groups, w)]
    rss = float(sum(x @ x for x in res))
    units = [k[1] for k in law.keys] + [u for _, _, u in off]
    return LawFit(law, names, units, v, cov, nm.quantile, nm.dof, res, rss, r.size, bool(sol.status > 0),
                  str(sol.message), int(sol.nfev), nm.groups, free, dropped, current_shift)


def _jacobian(residual, v: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian of the residuals in the scaled parameters v/scale (step 1e-4 of each)."""
    r0 = residual(v)
    J = np.empty((r0.size, v.size))
    for j in range(v.size):
        h = 1e-4 * max(abs(v[j] / scale[j]), 1.0) * scale[j]
        up, dn = v.copy(), v.copy()
        up[j] += h
        dn[j] -= h
        J[:, j] = (residual(up) - residual(dn)) / (2 * h) * scale[j]
    return J


@dataclass
class StaticResult:
    """What a static identification found (the fields ``sgcmg identify`` prints and writes).

    Attributes
    ----------
    spec : IdentifySpec
    identified : Params
        The prior with the fitted seed-law keys (the simulator's law) replaced.
    law : str
        The law of ``parameters`` (the prior's compliance law).
    parameters : dict
        ``{key: {estimate, prior, std_error, ci95, unit, nuisance, ...}}`` of that law and the offsets.
    model_comparison : dict or None
        With ``compare_laws``: ``{law: {aic, bic, residual_rms, n_parameters, parameters}}`` and ``best``.
    records : list of StaticRecord
    fits : dict of str to LawFit
    """

    spec: IdentifySpec
    identified: Params
    law: str
    parameters: dict
    correlation: dict
    residuals: dict
    converged: bool
    message: str
    records: list
    fits: dict
    model_comparison: dict | None
    timing: dict
    unidentifiable: dict = field(default_factory=dict)
    validation: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=lambda: {"warnings": []})
    #: Fitted keys on a bound of their law, each with a note (``at_bound`` in fit.json).
    at_bound: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The content of ``fit.json``."""
        fit = self.fits[self.law]
        out = {"static": True, "law": self.law, "formula": LAWS[self.law].formula, "parameters": self.parameters,
               "correlation": self.correlation, "residuals": self.residuals, "cost": 0.5 * fit.rss,
               "iterations": fit.nfev, "converged": self.converged, "message": self.message,
               "unidentifiable": self.unidentifiable, "at_bound": self.at_bound,
               "noise_model": {"method": "per-record residual variance on n - leverage degrees of freedom, "
                                         "autoregressive correlation in a sandwich covariance; Student t quantile "
                                         "at the effective sample size", "dof": fit.dof, "quantile": fit.quantile,
                               "records": dict(zip((r.label for r in self.records), fit.noise))},
               "records": {r.label: r.info for r in self.records}, "diagnostics": self.diagnostics,
               "consider": self.spec.consider}
        if self.model_comparison is not None:
            out["model_comparison"] = self.model_comparison
        out.update({"timing": self.timing, "file": str(self.spec.path), "base": self.spec.base_name,
                    "fit_requested": self.spec.fit,
                    "experiments": [{"label": e.label, "kind": e.kind.name, "file": str(e.file), "static": True,
                                     "locked_gimbal": e.locked_gimbal, "set": e.set, "offsets": list(e.offsets),
                                     "torque_source": e.torque_source, "resample": e.resample}
                                    for e in self.spec.experiments]})
        return out


def _comparison(fits: dict) -> dict:
    out = {}
    for name, f in fits.items():
        rms = math.sqrt(f.rss / f.n)
        out[name] = {"aic": f.aic, "bic": f.bic, "residual_rms": rms, "residual_rms_unit": "N·m",
                     "n_parameters": f.k, "n_samples": f.n, "converged": f.converged, "formula": f.law.formula,
                     "parameters": {k: {"estimate": v["estimate"], "ci95": v["ci95"], "std_error": v["std_error"],
                                        "unit": v["unit"], **({"at_bound": v["at_bound"]} if "at_bound" in v else {})}
                                    for k, v in f.entries().items()}}
    best = min(out, key=lambda n: out[n]["bic"])
    for v in out.values():
        v["delta_bic"] = v["bic"] - out[best]["bic"]
        v["delta_aic"] = v["aic"] - min(x["aic"] for x in out.values())
    out["best"] = best
    out["criterion"] = ("BIC = n·ln(RSS/n) + k·ln n, AIC = n·ln(RSS/n) + 2k over the same samples, k the law's "
                        "parameters and the offsets; the lowest BIC is best")
    return out


def _consider_total(entry: dict, shift: float, spec: IdentifySpec) -> dict:
    """The total interval of a fitted key with the ``[consider]`` keys: each moves the motor-current torque K_t·i_q·N
    by its relative sigma, and the key by ``shift`` per unit of that (1 sigma parts, in quadrature with the
    statistical standard error; the total interval ± 1.96 of it, as the replayed fits' ``ci95_total``)."""
    parts = {"statistical": entry["std_error"]}
    for key, sigma in spec.consider.items():
        parts[f"consider: {key}"] = float(abs(shift) * sigma / abs(float(spec.base.get(key))))
    total = math.sqrt(sum(v * v for v in parts.values()))
    est = entry["estimate"]
    return {"std_error_total": total, "ci95_total": [est - Z95 * total, est + Z95 * total],
            "uncertainty_parts": parts}


def identify_static(spec: IdentifySpec, models_params: list, *, say=None) -> StaticResult:
    """Fit the compliance law(s) to the static records of ``spec`` (every experiment static).

    ``models_params``: each experiment's prior with its ``set`` (:func:`.model.bench_params`).
    """
    say = say or (lambda text: None)
    t0 = time.perf_counter()
    records = [load_static_record(e, p) for e, p in zip(spec.experiments, models_params)]
    for rec in records:
        if rec.info["resample"]:
            say(f"{rec.label}: {rec.info['resample']['note']}")
        ts = rec.info["torque_source"]
        if ts["source"] == "motor_current":
            say(f"{rec.label}: torque from the motor current, T = K_t·i_q·N with K_t = "
                f"{ts['torque_constant_n_m_per_a']:.6g} N·m/A and N = {ts['ratio']:.6g} of the prior")
        say(f"{rec.label}: {rec.info['samples_used']} of {rec.info['samples']} samples fitted "
            f"({rec.info['left_out_reversals']} in load reversals left out"
            + (f", {rec.info['left_out_in_gaps']} inside gaps of the log" if rec.info["left_out_in_gaps"] else "")
            + ")" + (f"; {rec.info['left_out_missing_rows']} row(s) without a value left out"
                     if rec.info["left_out_missing_rows"] else ""))
    loop_warnings = [w for w in map(_loop_warning, records) if w]
    for line in loop_warnings:
        say(f"warning: {line}")
    offsets = {e.label: e.offsets for e in spec.experiments}
    law = spec.base.harmonic_drive.compliance_model
    names = list(LAWS) if spec.compare_laws else [law]
    fits = {}
    for name in names:
        fits[name] = fit_law(LAWS[name], records, offsets)
        say(f"law {name}: residual RMS {math.sqrt(fits[name].rss / fits[name].n):.4g} N·m, BIC "
            f"{fits[name].bic:.6g}")
    fit = fits[law]
    hd = spec.base.harmonic_drive
    parameters = {}
    for key, entry in fit.entries().items():
        section_key = key.split(".", 1)[1] if key.startswith("harmonic_drive.") else None
        prior = float(getattr(hd, section_key)) if section_key and hasattr(hd, section_key) else 0.0
        entry.update({"prior": prior, "nuisance": key.startswith("offset."),
                      "identified": entry["std_error"] is not None, "interval": "statistical",
                      "quantile": fit.quantile, "dof": fit.dof})
        if spec.consider and entry["std_error"] is not None:
            entry.update(_consider_total(entry, fit.current_shift[fit.names.index(key)], spec))
        parameters[key] = entry
    unidentifiable = {k: v["held"] for k, v in parameters.items() if "held" in v}
    at_bound = {k: _bound_note(v, fit.law, k) for k, v in parameters.items() if "at_bound" in v}
    plant = {k: v["estimate"] for k, v in parameters.items() if not v["nuisance"]}
    source = f"identified from {spec.path.name}"
    try:
        identified = with_overrides(spec.base, plant, origin=source).replace(source=source)
    except ParameterError as exc:
        raise ParameterError(f"{spec.path}: the fitted {law} law is not a valid parameter set: {exc}") from None
    residuals = {rec.label: {"flexspline_torque": float(np.sqrt(np.mean(r**2)))}
                 for rec, r in zip(records, fit.residual)}
    comparison = _comparison(fits) if spec.compare_laws else None
    if comparison:
        say("laws ranked by BIC: " + ", ".join(f"{n} (ΔBIC {comparison[n]['delta_bic']:.4g})"
                                                 for n in sorted(fits, key=lambda n: comparison[n]["bic"])))
    return StaticResult(spec, identified, law, parameters,
                        {"keys": [n for n, f in zip(fit.names, fit.free) if f],
                         "matrix": correlation(fit.cov[np.ix_(fit.free, fit.free)]).tolist()}, residuals, fit.converged,
                        fit.message, records, fits, comparison, {"total_s": time.perf_counter() - t0},
                        unidentifiable, diagnostics={"warnings": loop_warnings, "passed": not loop_warnings},
                        at_bound=at_bound)
