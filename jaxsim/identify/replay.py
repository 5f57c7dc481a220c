"""How a fit replays its recorded motions: the integrator, physics step, gravity and
parameters a recording says it was made with (:func:`plan_replay`), and the warning when
the fit simulates with other ones."""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxsim.identify.setup import DEFAULT_MAX_DT, FitSettings, Setup, recording_list
from jaxsim.recording import RecordedSettings
from jaxsim.tune import TuneInputError

OTHER_SETTINGS_BIAS = ("the fitted values absorb the difference of the two discretisations "
                       "(measured on a box in python -m experiments.identification_step_bias:"
                       " experiments/results/cpu/identification-step-bias.json)")
"""What the warning of a replay with other settings than the recorded ones says. The bias
depends on the model and the motion, so it is stated, not quantified; the experiment
measures it for a bouncing, sliding box."""


@dataclasses.dataclass(frozen=True)
class Replay:
    """How a fit replays its recordings (:func:`plan_replay`).

    Attributes:
      settings: the fit's :class:`FitSettings` (integrator, physics step, gravity).
      params: the recorded parameter sections applied to what is not fitted (the
        fitted names removed), {} when none recorded.
      source: ``"recorded"`` (the recordings' own integrator and physics step) or
        ``"chosen"`` (the defaults or the user's ``--integrator``/``--dt``).
      recorded: the recordings' :class:`RecordedSettings`, or ``None``.
      note: the line saying how the fit replays; warning: a line when the fit replays
        other settings than the recorded ones, else ``None``.
    """

    settings: FitSettings
    params: dict
    source: str
    recorded: RecordedSettings | None
    note: str
    warning: str | None

    def summary(self, setup: Setup) -> dict:
        """The ``replay`` entry of ``summary.json``."""
        return {"source": self.source, "integrator": setup.settings.integrator,
                "dt": setup.dt, "substeps": setup.substeps,
                "gravity": np.asarray(setup.model.gravity).tolist(),
                "recorded_params_applied": self.params,
                "recorded": None if self.recorded is None else self.recorded.raw}


def recorded_settings(recs) -> RecordedSettings | None:
    """The recorded settings shared by ``recs`` (``None`` when none records them);
    :class:`TuneInputError` when two recordings record different physics (integrator,
    dt, params, gravity) or only some record it."""
    recs = recording_list(recs)
    first = recs[0].settings
    for r in recs[1:]:
        a = None if first is None else first.physics()
        b = None if r.settings is None else r.settings.physics()
        if a != b:
            raise TuneInputError(f"{r.source}: records other settings than {recs[0].source} "
                                 f"({b} vs {a}); fit them separately")
    return first


def _without_fitted(params: dict, names) -> dict:
    return {section: {k: v for k, v in values.items() if k not in names}
            for section, values in params.items() if section in ("contact", "actuator",
                                                                  "model")}


def plan_replay(recs, names, base: FitSettings, integrator: str | None = None,
                dt: float | None = None) -> Replay:
    """How the fit of ``names`` replays ``recs``: when they record their settings
    (:func:`recorded_settings`) the fit uses the recorded integrator, the recorded physics
    step exactly (``exact_dt``), the recorded gravity, and the recorded ``params`` for
    every parameter it does not fit; ``integrator``/``dt`` (the user's ``--integrator``,
    ``--dt`` as the largest physics step; ``None``: not given) override the record, and a
    warning names both. Without a record: ``integrator`` or ``"rk4"``, ``dt`` or
    :data:`DEFAULT_MAX_DT`. ``base`` gives the rest (window, gradient, ...).
    :class:`TuneInputError` when the recorded save_dt is not an integer multiple of the
    recorded dt."""
    recs = recording_list(recs)
    recorded = recorded_settings(recs)
    sample_dt = recs[0].sample_dt
    if recorded is None or (recorded.integrator is None and recorded.dt is None):
        settings = dataclasses.replace(base, integrator=integrator or "rk4",
                                       max_dt=dt or DEFAULT_MAX_DT, exact_dt=False,
                                       gravity=None if recorded is None else recorded.gravity)
        step = sample_dt / settings.steps_per_sample(sample_dt)
        note = (f"the reference does not record its integrator and step: fitting with "
                f"{settings.integrator}, dt {step:.6g} s")
        params = {} if recorded is None else _without_fitted(recorded.params, names)
        return Replay(settings, params, "chosen", recorded, note, None)
    if recorded.dt is not None and recorded.save_dt is not None:
        n = round(recorded.save_dt / recorded.dt)
        if n < 1 or abs(n * recorded.dt - recorded.save_dt) > 1e-6 * recorded.save_dt:
            raise TuneInputError(f"{recs[0].source}: the recorded save_dt "
                                 f"{recorded.save_dt:g} s is not an integer multiple of its "
                                 f"dt {recorded.dt:g} s: pass --dt to choose the fit's step")
    chosen_integrator = integrator or recorded.integrator or "rk4"
    if dt is not None:
        settings = dataclasses.replace(base, integrator=chosen_integrator, max_dt=dt,
                                       exact_dt=False, gravity=recorded.gravity)
    elif recorded.dt is not None:
        settings = dataclasses.replace(base, integrator=chosen_integrator, max_dt=recorded.dt,
                                       exact_dt=True, gravity=recorded.gravity)
    else:
        settings = dataclasses.replace(base, integrator=chosen_integrator,
                                       max_dt=DEFAULT_MAX_DT, exact_dt=False,
                                       gravity=recorded.gravity)
    step = (settings.max_dt if settings.exact_dt
            else sample_dt / settings.steps_per_sample(sample_dt))
    same_step = recorded.dt is not None and abs(step - recorded.dt) <= 1e-9 * recorded.dt
    same = chosen_integrator == recorded.integrator and same_step
    made = (f"{recorded.integrator or 'an unrecorded integrator'}, dt "
            + (f"{recorded.dt:g} s" if recorded.dt is not None else "unrecorded"))
    precision = f", {recorded.precision} run (fit in float64)" if recorded.precision else ""
    warning = None
    if same:
        note = f"replaying the reference's settings: {made}{precision}"
    else:
        note = f"fitting with {chosen_integrator}, dt {step:.6g} s (the reference: {made})"
        warning = (f"fitting with {chosen_integrator} at dt {step:.6g} s a reference made "
                   f"by {made}: {OTHER_SETTINGS_BIAS}"
                   + ("; leave out --integrator/--dt to replay the recorded settings"
                      if integrator is not None or dt is not None else ""))
    return Replay(settings, _without_fitted(recorded.params, names),
                  "recorded" if same else "chosen", recorded, note, warning)


def merge_params(recorded: dict, user: dict | None) -> dict:
    """Parameter sections: ``recorded`` with the user's (``--params``) on top, by name."""
    out = {k: dict(v) for k, v in recorded.items()}
    for section, values in (user or {}).items():
        out.setdefault(section, {}).update(values)
    return {k: v for k, v in out.items() if v}

