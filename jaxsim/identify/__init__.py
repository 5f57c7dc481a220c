"""Identification: fit contact and model parameters so that our trajectory matches a
recorded motion (``jaxsim tune impedance``).

A fit goes through these stages, one module each:

1. :mod:`~jaxsim.identify.setup`: the fit's settings (:class:`FitSettings`), its float64
   model and scene, the fitted names and their starting values, all checked
   (:func:`setup_fit`, :func:`check_job`). The motion is a :class:`jaxsim.recording.Recording`
   read from a file (:mod:`jaxsim.recording`), simulated by
   :mod:`~jaxsim.identify.synthetic` (known parameters, and noisy copies) or by MJX
   (:mod:`~jaxsim.identify.mjx_drop`).
2. :mod:`~jaxsim.identify.replay`: the integrator, step and parameters the recording says
   it was made with (:func:`plan_replay`).
3. :mod:`~jaxsim.identify.residual`: the multiple-shooting residual, its exact Jacobian
   and the least-squares problem (:func:`make_problem`) that :func:`jaxsim.tune.optimise`
   solves.
4. :mod:`~jaxsim.identify.intervals`: intervals at the optimum and the ``determined`` rule
   (:func:`uncertainty`).
5. :mod:`~jaxsim.identify.compare`: whole-trajectory and windowed mismatch with the
   recording (:func:`mismatch`, :func:`window_mismatch`).
6. :mod:`~jaxsim.identify.job`: the jobs that run the stages and write the outputs
   (:func:`run_fit`, :func:`run_synthetic`, :func:`heldout_report`).

The stages' public names are importable from ``jaxsim.identify``.
"""

from jaxsim.identify.compare import (contact_free_samples, mismatch, recording_depth,
                                     settle_time, simulate_recording, window_mismatch)
from jaxsim.identify.intervals import (BOOTSTRAP_REPLICATES, COLLINEAR, DETERMINED_FRACTION,
                                       DETERMINED_RULE, STEP_BIAS_ITERATIONS,
                                       UNCERTAINTY_KEYS, bootstrap_counts, bootstrap_refits,
                                       half_step_bias, half_step_least_squares,
                                       half_step_setup, parameter_unit, refit, uncertainty,
                                       window_sums)
from jaxsim.identify.job import heldout_report, run_fit, run_synthetic
from jaxsim.identify.mjx_drop import mjx_drop_recording
from jaxsim.identify.replay import (OTHER_SETTINGS_BIAS, Replay, merge_params, plan_replay,
                                    recorded_settings)
from jaxsim.identify.residual import (ANGLE_LENGTH, FORCE_LENGTH, SIGMA, make_problem,
                                      replay_controller, residual_and_jacobian_fn,
                                      residual_fn, residual_windows, window_data,
                                      window_least_squares, window_residual)
from jaxsim.identify.setup import (DEFAULT_MAX_DT, DEFAULT_WINDOW, FIT_DEFAULT, FitSettings,
                                   Setup, base_scene, check_job, coordinate_groups,
                                   fit_model, parse_fit, recording_list, setup_fit,
                                   starting_values)
from jaxsim.identify.synthetic import (BOX_MODELS, HOLD_KD, HOLD_KP, RECORDING_DT,
                                       RECORDING_INTEGRATOR, SAMPLE_DT, SYNTHETIC_CASES,
                                       SYNTHETIC_FIXED, SYNTHETIC_TRUTH, noisy_recording,
                                       synthetic_model, synthetic_recording, synthetic_start)

__all__ = [
    # setup
    "DEFAULT_MAX_DT", "DEFAULT_WINDOW", "FIT_DEFAULT", "FitSettings", "Setup", "base_scene",
    "check_job", "coordinate_groups", "fit_model", "parse_fit", "recording_list",
    "setup_fit", "starting_values",
    # replay
    "OTHER_SETTINGS_BIAS", "Replay", "merge_params", "plan_replay", "recorded_settings",
    # residual
    "ANGLE_LENGTH", "FORCE_LENGTH", "SIGMA", "make_problem", "replay_controller",
    "residual_and_jacobian_fn", "residual_fn", "residual_windows", "window_data",
    "window_least_squares", "window_residual",
    # intervals
    "BOOTSTRAP_REPLICATES", "COLLINEAR", "DETERMINED_FRACTION", "DETERMINED_RULE",
    "STEP_BIAS_ITERATIONS", "UNCERTAINTY_KEYS", "bootstrap_counts", "bootstrap_refits",
    "half_step_bias", "half_step_least_squares", "half_step_setup", "parameter_unit",
    "refit", "uncertainty", "window_sums",
    # compare
    "contact_free_samples", "mismatch", "recording_depth", "settle_time",
    "simulate_recording", "window_mismatch",
    # synthetic, mjx_drop
    "BOX_MODELS", "HOLD_KD", "HOLD_KP", "RECORDING_DT", "RECORDING_INTEGRATOR", "SAMPLE_DT",
    "SYNTHETIC_CASES", "SYNTHETIC_FIXED", "SYNTHETIC_TRUTH", "noisy_recording",
    "synthetic_model", "synthetic_recording", "synthetic_start", "mjx_drop_recording",
    # job
    "heldout_report", "run_fit", "run_synthetic",
]
