"""How a fit replays its recorded motions: the integrator, physics step, gravity and
parameters a recording says it was made with (:func:`plan_replay`), and the warning when
the fit simulates with other ones."""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxsim.identify.setup import DEFAULT_MAX_DT, FitSettings, Setup, reference_list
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
    """How a fit replays its references (:func:`plan_replay`).

    Attributes:
      settings: the fit's :class:`FitSettings` (integrator, physics step, gravity).
      params: the recorded parameter sections applied to what is not fitted (the
        fitted names removed), {} when none recorded.
      source: ``"recorded"`` (the references' own integrator and physics step) or
        ``"chosen"`` (the defaults or the user's ``--integrator``/``--dt``).
      recorded: the references' :class:`RecordedSettings`, or ``None``.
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


def recorded_settings(refs) -> RecordedSettings | None:
    """The recorded settings shared by ``refs`` (``None`` when none records them);
    :class:`TuneInputError` when two references record different physics (integrator,
    dt, params, gravity) or only some record it."""
    refs = reference_list(refs)
    first = refs[0].settings
    for r in refs[1:]:
        a = None if first is None else first.physics()
        b = None if r.settings is None else r.settings.physics()
        if a != b:
            raise TuneInputError(f"{r.source}: records other settings than {refs[0].source} "
                                 f"({b} vs {a}); fit them separately")
    return first


def _without_fitted(params: dict, names) -> dict:
    return {section: {k: v for k, v in values.items() if k not in names}
            for section, values in params.items() if section in ("contact", "actuator",
                                                                  "model")}


def plan_replay(refs, names, base: FitSettings, integrator: str | None = None,
                dt: float | None = None) -> Replay:
    """How the fit of ``names`` replays ``refs``: when they record their settings
    (:func:`recorded_settings`) the fit uses the recorded integrator, the recorded physics
    step exactly (``exact_dt``), the recorded gravity, and the recorded ``params`` for
    every parameter it does not fit; ``integrator``/``dt`` (the user's ``--integrator``,
    ``--dt`` as the largest physics step; ``None``: not given) override the record, and a
    warning names both. Without a record: ``integrator`` or ``"rk4"``, ``dt`` or
    :data:`DEFAULT_MAX_DT`. ``base`` gives the rest (window, gradient, ...).
    :class:`TuneInputError` when the recorded save_dt is not an integer multiple of the
    recorded dt."""
    refs = reference_list(refs)
    rec = recorded_settings(refs)
    sample_dt = refs[0].sample_dt
    if rec is None or (rec.integrator is None and rec.dt is None):
        settings = dataclasses.replace(base, integrator=integrator or "rk4",
                                       max_dt=dt or DEFAULT_MAX_DT, exact_dt=False,
                                       gravity=None if rec is None else rec.gravity)
        step = sample_dt / settings.steps_per_sample(sample_dt)
        note = (f"the reference does not record its integrator and step: fitting with "
                f"{settings.integrator}, dt {step:.6g} s")
        return Replay(settings, {} if rec is None else _without_fitted(rec.params, names),
                      "chosen", rec, note, None)
    if rec.dt is not None and rec.save_dt is not None:
        n = round(rec.save_dt / rec.dt)
        if n < 1 or abs(n * rec.dt - rec.save_dt) > 1e-6 * rec.save_dt:
            raise TuneInputError(f"{refs[0].source}: the recorded save_dt {rec.save_dt:g} s is "
                                 f"not an integer multiple of its dt {rec.dt:g} s: pass --dt "
                                 f"to choose the fit's step")
    chosen_integrator = integrator or rec.integrator or "rk4"
    if dt is not None:
        settings = dataclasses.replace(base, integrator=chosen_integrator, max_dt=dt,
                                       exact_dt=False, gravity=rec.gravity)
    elif rec.dt is not None:
        settings = dataclasses.replace(base, integrator=chosen_integrator, max_dt=rec.dt,
                                       exact_dt=True, gravity=rec.gravity)
    else:
        settings = dataclasses.replace(base, integrator=chosen_integrator,
                                       max_dt=DEFAULT_MAX_DT, exact_dt=False,
                                       gravity=rec.gravity)
    step = (settings.max_dt if settings.exact_dt
            else sample_dt / settings.steps_per_sample(sample_dt))
    same_step = rec.dt is not None and abs(step - rec.dt) <= 1e-9 * rec.dt
    same = chosen_integrator == rec.integrator and same_step
    made = (f"{rec.integrator or 'an unrecorded integrator'}, dt "
            + (f"{rec.dt:g} s" if rec.dt is not None else "unrecorded"))
    precision = f", {rec.precision} run (fit in float64)" if rec.precision else ""
    warning = None
    if same:
        note = f"replaying the reference's settings: {made}{precision}"
    else:
        note = f"fitting with {chosen_integrator}, dt {step:.6g} s (the reference: {made})"
        warning = (f"fitting with {chosen_integrator} at dt {step:.6g} s a reference made "
                   f"by {made}: {OTHER_SETTINGS_BIAS}"
                   + ("; leave out --integrator/--dt to replay the recorded settings"
                      if integrator is not None or dt is not None else ""))
    return Replay(settings, _without_fitted(rec.params, names),
                  "recorded" if same else "chosen", rec, note, warning)


def merge_params(recorded: dict, user: dict | None) -> dict:
    """Parameter sections: ``recorded`` with the user's (``--params``) on top, by name."""
    out = {k: dict(v) for k, v in recorded.items()}
    for section, values in (user or {}).items():
        out.setdefault(section, {}).update(values)
    return {k: v for k, v in out.items() if v}

