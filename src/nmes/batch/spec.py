"""What a batch run needs, as structure-of-arrays, built from a scenario's components.

A :class:`BatchSpec` holds the plant (packed ``(N_PARAMS, B)`` parameters), the
controller object and its gains as ``(B,)`` rows, the per-subject physical delay, the
sensor, the disturbance and the per-subject noise streams. :func:`from_built` makes
one from a :class:`nmes.experiments.registry.Built` so that a batch run computes the
same trial as ``built.simulate()``; cohorts override the per-subject parts.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from nmes.controllers.rise import Rise
from nmes.errors import ConfigError
from nmes.plants.knee import KneePlant
from nmes.signals.disturbances import NoDisturbance, SumOfSinesDisturbance
from nmes.signals.sensors import EncoderSensor, IdealSensor
from nmes.sim.delay import delay_samples
from nmes.sim.integrators import substeps_per_sample


def _controller_classes():
    from nmes.controllers.nn_rise import NNRise
    from nmes.controllers.predictor import PDCompensated

    return NNRise, PDCompensated


def per_subject(value, batch: int, name: str) -> np.ndarray:
    """A float or a ``(B,)`` / ``(B, 1)`` array as a contiguous ``(B,)`` float row."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        return np.full(batch, float(a))
    if a.size == batch:
        return np.ascontiguousarray(a.reshape(batch))
    if a.size == 1:
        return np.full(batch, float(a.reshape(())))
    raise ConfigError(name, f"must be a number or one value per subject ({batch}), got {a.shape}")


@dataclass(frozen=True, slots=True, kw_only=True)
class BatchSpec:
    plant: KneePlant
    controller: object
    reference: object
    stimulation: object
    sensor: object
    disturbance: object
    dt: float
    duration_s: float
    integration_step_s: float
    delay_samples: np.ndarray  # (B,) int, the physical input delay per subject
    settle_s: float
    batch: int
    x0: np.ndarray  # (B, n_x)
    noise_seeds: tuple | None = None  # one SeedSequence per subject, or None (no noise)
    meta: dict = field(default_factory=dict)

    @property
    def T(self) -> int:
        return int(round(self.duration_s / self.dt))

    @property
    def nsub(self) -> int:
        return substeps_per_sample(self.dt, self.integration_step_s)

    @property
    def needs_noise(self) -> bool:
        return bool(getattr(self.sensor, "needs_noise", False))

    def subset(self, idx) -> BatchSpec:
        """The spec of subjects ``idx`` alone (for replaying subjects one at a time)."""
        idx = np.atleast_1d(np.asarray(idx))
        return replace(
            self,
            plant=_subset_plant(self.plant, self.batch, idx),
            controller=_subset_obj(self.controller, self.batch, idx),
            disturbance=_subset_obj(self.disturbance, self.batch, idx),
            delay_samples=self.delay_samples[idx],
            batch=len(idx),
            x0=self.x0[idx],
            noise_seeds=None if self.noise_seeds is None else tuple(
                self.noise_seeds[i] for i in idx),
        )


def _subset_array(v, batch, idx):
    a = np.asarray(v)
    if a.ndim >= 1 and a.shape[0] == batch and not isinstance(v, tuple):
        return a[idx]
    return v


def _subset_obj(obj, batch, idx):
    import dataclasses

    if obj is None or not dataclasses.is_dataclass(obj):
        return obj
    ch = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == batch:
            ch[f.name] = v[idx]
    return replace(obj, **ch) if ch else obj


def _subset_plant(plant, batch, idx):
    return replace(plant, params=_subset_obj(plant.params, batch, idx),
                   muscle=_subset_obj(plant.muscle, batch, idx))


def check_supported(spec: BatchSpec) -> None:
    """Refuse, with a one-line error, what the compiled kernel does not model."""
    NNRise, PDCompensated = _controller_classes()
    if not isinstance(spec.plant, KneePlant):
        raise ConfigError("plant.kind", "the batch engine runs the knee plant only")
    if spec.plant.state_delay_s:
        raise ConfigError("plant.state_delay_s", "the batch engine has no state delay")
    if not isinstance(spec.controller, Rise | NNRise | PDCompensated):
        raise ConfigError(
            "controller.kind",
            f"the batch engine runs rise, nn_rise and pd_compensated (got "
            f"{type(spec.controller).__name__})",
        )
    if spec.controller.n_out != 1:
        raise ConfigError("controller.n_out", "the knee has one input")
    if isinstance(spec.controller, PDCompensated) and (
            np.ndim(spec.controller.delay_s) or np.ndim(spec.controller.B) > 2):
        raise ConfigError("controller.delay_s", "the batch engine takes one assumed delay and "
                          "one B for the whole batch; run per-member settings with "
                          "nmes.sim.loop.simulate")
    if not isinstance(spec.sensor, IdealSensor | EncoderSensor):
        raise ConfigError("sensor.kind", "the batch engine models the ideal and encoder sensors")
    if isinstance(spec.sensor, EncoderSensor) and spec.sensor.acceleration:
        raise ConfigError("sensor.acceleration", "not used by these controllers; set false")
    if not isinstance(spec.disturbance, NoDisturbance | SumOfSinesDisturbance | type(None)):
        raise ConfigError("disturbance.kind", "the batch engine models none and spasticity")
    if spec.stimulation is not None and spec.stimulation.variable != "amplitude":
        raise ConfigError("stimulation.variable", "the batch engine models amplitude only")
    if abs(spec.controller.dt - spec.dt) > 1e-12:
        raise ConfigError("controller.dt", f"must equal sim.dt_s ({spec.dt})")


def from_built(built, *, input_delay_s=None, noise_seeds="scenario") -> BatchSpec:
    """The batch spec of a built scenario (``nmes.experiments.registry.build``).

    ``input_delay_s``: None (the scenario's), a float, or one delay per subject (s).
    ``noise_seeds``: "scenario" uses the per-subject streams of
    :func:`nmes.sim.loop.simulate` (``SeedSequence(seed).spawn(B)``), so the batch run
    equals ``built.simulate()``; or a sequence of one SeedSequence per subject.
    """
    if built.input_limit is not None:
        raise ConfigError("sim.input_limit", "not supported by the batch engine (knee only)")
    B = built.batch
    d = built.input_delay_s if input_delay_s is None else input_delay_s
    dl = np.asarray(d, dtype=float)
    dl = np.full(B, float(dl)) if dl.ndim == 0 else dl.reshape(B)
    dsamp = np.array([delay_samples(float(v), built.dt) for v in dl], dtype=np.int64)
    seeds = None
    if getattr(built.sensor, "needs_noise", False):
        if isinstance(noise_seeds, str):
            seeds = tuple(np.random.SeedSequence(built.seed).spawn(B))
        else:
            seeds = tuple(noise_seeds)
            if len(seeds) != B:
                raise ConfigError("noise_seeds", f"need one per subject ({B})")
    x0 = built.plant.initial_state(B) if built.x0 is None else np.asarray(built.x0, float)
    spec = BatchSpec(
        plant=built.plant,
        controller=built.controller,
        reference=built.reference,
        stimulation=built.stimulation,
        sensor=built.sensor,
        disturbance=built.disturbance,
        dt=built.dt,
        duration_s=built.duration_s,
        integration_step_s=built.integration_step_s,
        delay_samples=dsamp,
        settle_s=built.settle_s,
        batch=B,
        x0=x0,
        noise_seeds=seeds,
        meta={"scenario": built.scenario.name, "seed": built.seed},
    )
    check_supported(spec)
    return spec
