"""Virtual subjects: people with two legs whose parameters vary as people do.

Every subject i of a cohort with seed s draws from its own
``numpy.random.SeedSequence(s, spawn_key=(i,))`` (the i-th child of
``SeedSequence(s).spawn(...)``), so any subject, or any slice of subjects, can be
generated and replayed alone: ``generate(1, seed=s, first=i)`` is subject i.

Parameters are drawn in two layers: a subject layer (body size, strength, passive
tissue, recruitment, delay, fatigue) and a leg layer (small left/right asymmetries).
Sizes scale the scenario's nominal leg (its ``[plant]`` values, themselves the defaults of
:mod:`nmes.plants.knee` and :mod:`nmes.plants.muscle` unless overridden), so the median
subject is close to the nominal one. The distributions, with their sources and status
(seed / code / recalled / guess, as in docs/parameters.md), are listed in
:data:`DISTRIBUTIONS` and in docs/population.md.

Trial-to-trial variation (:func:`trial_variation`): each trial of a leg has its own
seed ``SeedSequence(s, spawn_key=(i, leg, 1 + trial))`` for the sensor-noise stream and
the phases and frequencies of a spasticity-like disturbance torque tau_d whose RMS is a
property of the subject's leg, so repeated trials of one leg differ as the four
successive trials of Table 3-1 do, and any trial can be replayed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from nmes.errors import ConfigError
from nmes.plants.emd import EmdParams
from nmes.plants.knee import KneeParams
from nmes.plants.muscle import MuscleParams
from nmes.signals.disturbances import SumOfSinesDisturbance, spasticity

LEGS = ("left", "right")

# Reference body for the nominal leg: the default shank + foot mass 4.3 kg is 6.1 % of
# 70.5 kg (Winter's segment fractions: shank 4.65 %, foot 1.45 % of body mass).
BODY_MASS_REF_KG = 70.5
HEIGHT_REF_M = 1.72

# name: (layer, law, spread, source). law "lognormal": factor exp(N(0, sigma)) with sigma
# from the coefficient of variation; "normal": additive N(0, spread) in the parameter's
# unit. Body mass and height are the subject's; m, l and I_com follow from them.
DISTRIBUTIONS: dict[str, tuple[str, str, float, str]] = {
    "body_mass_kg": ("subject", "lognormal", 0.17,
                     "adult body mass, median 72 kg, CV about 17 % (surveys) [recalled]"),
    "height_m": ("subject", "normal", 0.09,
                 "adult stature, 1.72 m +- 0.09 m [recalled]"),
    "m": ("leg", "lognormal", 0.02,
          "shank + foot = 6.1 % of body mass (Winter) x 2 % left/right asymmetry [recalled]"),
    "l": ("leg", "lognormal", 0.01, "scales with stature; 1 % asymmetry [recalled + guess]"),
    "I_com": ("leg", "derived", 0.0, "I_com ~ m (stature)^2, same radius of gyration [derived]"),
    "k1": ("subject", "lognormal", 0.30, "passive elastic stiffness varies widely [guess]"),
    "k2": ("subject", "lognormal", 0.10, "shape of the elastic moment [guess]"),
    "k3": ("subject", "normal", 0.05, "elastic rest angle, rad [guess]"),
    "B1": ("subject", "lognormal", 0.30, "Coulomb-like damping [guess]"),
    "B2": ("subject", "lognormal", 0.30, "tanh slope of the damping [guess]"),
    "B3": ("subject", "lognormal", 0.30, "viscous damping, 0.27-0.6 N m s/rad [recalled/code]"),
    "F_max": ("subject+leg", "lognormal", 0.10,
              "force recruited by the surface electrodes: 10 % between people, 5 % between "
              "legs; fitted so that the RMS error over 80 legs has Table 3-2's SD (quadriceps "
              "strength itself varies about 25 %) [calibrated: Table 3-2]"),
    "V_min": ("subject+leg", "lognormal above 10 V", 1.5,
              "recruitment threshold: 10 V (the stimulator's floor, Fig. 5-10) + a lognormal "
              "excess with the nominal's median (5 V) [calibrated: Tables 3-4/3-5 voltages]"),
    "V_max": ("subject", "lognormal", 0.10,
              "recruitment span V_max - V_min around the nominal's, so a threshold shifts "
              "the whole curve [guess]"),
    "w": ("subject", "lognormal", 0.15, "calcium dynamics rate of (4-5) [guess]"),
    "phi_min": ("subject", "normal", 0.05, "fatigue floor of (4-7), clipped to 0.05-0.5 [guess]"),
    "T_f": ("subject", "lognormal", 0.30, "fatigue time constant of (4-7) [guess]"),
    "T_r": ("subject", "lognormal", 0.30, "recovery time constant of (4-7) [guess]"),
    "delay_s": ("subject+leg", "normal", EmdParams().subject_sd,
                "EMD: subject sd 8 ms (Table 5-4 spread, nmes.plants.emd) + 3 ms per leg, "
                "clipped to 20-150 ms [seed + guess]"),
    "spasticity_rms_nm": ("leg", "lognormal", 0.5,
                          "tau_d RMS, median 0.3 N m, CV 50 % [guess]"),
}
LEG_SD = {"F_max": 0.05, "V_min": 1.0, "delay_s": 0.003}
V_FLOOR = 10.0  # V, the stimulator's lower limit (Fig. 5-10): thresholds lie above it
V_MIN_MAX = 45.0  # V, clip of the recruitment threshold
SPASTICITY_MEDIAN_NM = 0.3
KNEE_VARIED = ("m", "l", "I_com", "k1", "k2", "k3", "B1", "B2", "B3")
MUSCLE_VARIED = ("F_max", "V_min", "V_max", "w", "phi_min", "T_f", "T_r")


def subject_seed(seed: int, i: int) -> np.random.SeedSequence:
    """Subject i's seed sequence: the i-th child of SeedSequence(seed)."""
    return np.random.SeedSequence(seed, spawn_key=(int(i),))


def trial_seed(seed: int, i: int, leg: int, trial: int = 0) -> np.random.SeedSequence:
    """The seed sequence of trial ``trial`` of leg ``leg`` (0 left, 1 right) of subject i."""
    return np.random.SeedSequence(seed, spawn_key=(int(i), int(leg), 1 + int(trial)))


def _sigma(cv: float) -> float:
    return float(np.sqrt(np.log1p(cv * cv)))


def _clip(x, lo: float, hi: float) -> float:
    """``float(np.clip(x, lo, hi))`` for a finite scalar, without numpy's per-call cost."""
    return float(min(max(x, lo), hi))


# the lognormal sigmas, computed once (a subject draws 18 factors)
_SIGMAS = {k: _sigma(v[2]) for k, v in DISTRIBUTIONS.items()}
_SIGMA_LEG_F_MAX = _sigma(LEG_SD["F_max"])


@dataclass(frozen=True, slots=True, kw_only=True)
class Cohort:
    """Legs of subjects ``first .. first + n - 1`` as structure-of-arrays, shape (2n,).

    Row 2 j is the left leg of subject first + j, row 2 j + 1 its right leg.
    ``knee`` / ``muscle`` hold (2n,) arrays for the fields they vary (the rest stay
    nominal), ``delay_s`` the per-leg electromechanical delay and
    ``spasticity_rms_nm`` the per-leg disturbance level.
    """

    seed: int
    subject: np.ndarray  # (2n,) int
    leg: np.ndarray  # (2n,) int, 0 left, 1 right
    body_mass_kg: np.ndarray
    height_m: np.ndarray
    knee: dict
    muscle: dict
    delay_s: np.ndarray
    spasticity_rms_nm: np.ndarray
    nominal_knee: KneeParams
    nominal_muscle: MuscleParams

    @property
    def size(self) -> int:
        return int(self.subject.size)

    def knee_params(self) -> KneeParams:
        return dataclasses.replace(self.nominal_knee, **self.knee)

    def muscle_params(self) -> MuscleParams:
        return dataclasses.replace(self.nominal_muscle, **self.muscle)

    def overrides(self) -> dict:
        """(2n,) arrays keyed by plant field, for ``knee_from_config(cfg, overrides)``."""
        return {**self.knee, **self.muscle}

    def columns(self) -> dict:
        """Parameter columns (units in the names) for the cohort table."""
        out = {
            "subject": self.subject,
            "leg": np.array([LEGS[v] for v in self.leg]),
            "body_mass_kg": self.body_mass_kg,
            "height_m": self.height_m,
        }
        units = {"m": "kg", "l": "m", "I_com": "kg_m2", "k1": "N_m_rad", "k2": "1_rad",
                 "k3": "rad", "B1": "N_m", "B2": "s_rad", "B3": "N_m_s_rad", "F_max": "N",
                 "V_min": "V", "V_max": "V", "w": "rad_s", "phi_min": "1", "T_f": "s",
                 "T_r": "s"}
        for k, v in {**self.knee, **self.muscle}.items():
            out[f"{k}_{units[k]}"] = v
        out["delay_s"] = self.delay_s
        out["spasticity_rms_nm"] = self.spasticity_rms_nm
        return out


def generate(
    n: int,
    *,
    seed: int,
    first: int = 0,
    nominal_knee: KneeParams | None = None,
    nominal_muscle: MuscleParams | None = None,
    nominal_delay_s: float = 0.070,
) -> Cohort:
    """Subjects ``first .. first + n - 1`` of the cohort with this seed (both legs each)."""
    if n < 1:
        raise ConfigError("--subjects", f"must be >= 1 (got {n})")
    if first < 0:
        raise ConfigError("first", f"must be >= 0 (got {first})")
    kn = KneeParams() if nominal_knee is None else nominal_knee
    mu = MuscleParams() if nominal_muscle is None else nominal_muscle
    rows: dict[str, list] = {k: [] for k in (*KNEE_VARIED, *MUSCLE_VARIED, "delay_s",
                                             "spasticity_rms_nm", "body_mass_kg", "height_m")}
    for i in range(first, first + n):
        _draw_subject(np.random.default_rng(subject_seed(seed, i)), kn, mu, nominal_delay_s, rows)
    arr = {k: np.asarray(v, dtype=float) for k, v in rows.items()}
    subj = np.repeat(np.arange(first, first + n), 2)
    return Cohort(
        seed=seed,
        subject=subj,
        leg=np.tile([0, 1], n),
        body_mass_kg=arr.pop("body_mass_kg"),
        height_m=arr.pop("height_m"),
        knee={k: arr[k] for k in KNEE_VARIED},
        muscle={k: arr[k] for k in MUSCLE_VARIED},
        delay_s=arr["delay_s"],
        spasticity_rms_nm=arr["spasticity_rms_nm"],
        nominal_knee=kn,
        nominal_muscle=mu,
    )


def _draw_subject(rng, kn, mu, delay0, rows) -> None:
    """Draw one subject (fixed order of draws: the order is part of the seed contract)."""
    z = rng.standard_normal(20)  # subject layer
    zl = rng.standard_normal((2, 8))  # leg layer, left then right

    def ln(key, zz):
        return np.exp(_SIGMAS[key] * zz)

    M = 72.0 * ln("body_mass_kg", z[0])
    M = _clip(M, 45.0, 130.0)
    H = _clip(HEIGHT_REF_M + DISTRIBUTIONS["height_m"][2] * z[1], 1.50, 1.95)
    strength = ln("F_max", z[2])
    vmin_excess = max(float(mu.V_min) - V_FLOOR, 0.0) * ln("V_min", z[3])
    span = (float(mu.V_max) - float(mu.V_min)) * ln("V_max", z[4])
    delay = delay0 + DISTRIBUTIONS["delay_s"][2] * z[5]
    subj = {
        "k1": float(kn.k1) * ln("k1", z[6]),
        "k2": float(kn.k2) * ln("k2", z[7]),
        "k3": float(kn.k3) + DISTRIBUTIONS["k3"][2] * z[8],
        "B1": float(kn.B1) * ln("B1", z[9]),
        "B2": float(kn.B2) * ln("B2", z[10]),
        "B3": float(kn.B3) * ln("B3", z[11]),
        "w": float(mu.w) * ln("w", z[12]),
        "phi_min": _clip(float(mu.phi_min) + DISTRIBUTIONS["phi_min"][2] * z[13], 0.05, 0.5),
        "T_f": float(mu.T_f) * ln("T_f", z[14]),
        "T_r": float(mu.T_r) * ln("T_r", z[15]),
    }
    for leg in range(2):
        zz = zl[leg]
        m = float(kn.m) * (M / BODY_MASS_REF_KG) * ln("m", zz[0])
        scale_h = H / HEIGHT_REF_M
        l_ = float(kn.l) * scale_h * ln("l", zz[1])
        rows["m"].append(m)
        rows["l"].append(l_)
        rows["I_com"].append(float(kn.I_com) * (m / float(kn.m)) * scale_h**2)
        for k, v in subj.items():
            rows[k].append(v)
        rows["F_max"].append(float(mu.F_max) * strength * np.exp(_SIGMA_LEG_F_MAX * zz[2]))
        vm = _clip(V_FLOOR + vmin_excess + LEG_SD["V_min"] * zz[3], V_FLOOR, V_MIN_MAX)
        rows["V_min"].append(vm)
        rows["V_max"].append(vm + span)
        rows["delay_s"].append(_clip(delay + LEG_SD["delay_s"] * zz[4], 0.02, 0.15))
        rows["spasticity_rms_nm"].append(
            SPASTICITY_MEDIAN_NM * ln("spasticity_rms_nm", zz[5]))
        rows["body_mass_kg"].append(M)
        rows["height_m"].append(H)


@dataclass(frozen=True, slots=True, kw_only=True)
class TrialVariation:
    """One trial per leg: its disturbance torque and its sensor-noise seeds."""

    disturbance: SumOfSinesDisturbance
    noise_seeds: tuple


def trial_variation(cohort: Cohort, *, trial: int = 0, band_hz=(0.2, 2.0),
                    components: int = 4) -> TrialVariation:
    """Trial ``trial`` of every leg of the cohort (replayable per leg, see module doc)."""
    amps, oms, phs, noise = [], [], [], []
    for i, leg, rms in zip(cohort.subject, cohort.leg, cohort.spasticity_rms_nm):
        dist_ss, noise_ss = trial_seed(cohort.seed, i, leg, trial).spawn(2)
        d = spasticity([np.random.default_rng(dist_ss)], rms_nm=float(rms), band_hz=band_hz,
                       components=components)
        amps.append(d.amplitudes[0])
        oms.append(d.omegas[0])
        phs.append(d.phases[0])
        noise.append(noise_ss)
    return TrialVariation(
        disturbance=SumOfSinesDisturbance(amplitudes=np.array(amps), omegas=np.array(oms),
                                          phases=np.array(phs)),
        noise_seeds=tuple(noise),
    )
