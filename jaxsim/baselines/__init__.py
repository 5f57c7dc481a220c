"""Baseline dynamics: what MuJoCo C, MJX and Pinocchio compute for one state of a model, which
``jaxsim check`` (:mod:`jaxsim.check`) and the tests compare ours against.

One module per concern: :mod:`~jaxsim.baselines.mujoco_c` (MuJoCo C's smooth quantities and
actuation), :mod:`~jaxsim.baselines.mujoco_coupled` (MuJoCo C's equality rows held exactly),
:mod:`~jaxsim.baselines.mjx` (the same from MJX), :mod:`~jaxsim.baselines.pinocchio`
(Pinocchio's, in MuJoCo's layout), :mod:`~jaxsim.baselines.layout` (MuJoCo <-> Pinocchio
coordinates) and :mod:`~jaxsim.baselines.comparison` (the relative error); their public
names are imported here.

Every baseline function takes one state in MuJoCo's layout and returns float64 numpy arrays:

* ``qpos`` (nq,): per free joint [position (world, m), quaternion wxyz], per ball joint a
  quaternion wxyz, per hinge / slide joint the angle (rad) / displacement (m).
* ``qvel`` (nv,): per free joint [linear velocity of the body origin (world, m/s), angular velocity
  (body frame, rad/s)], per ball joint the angular velocity (body frame), hinge / slide rates.

The baseline dictionaries share these keys (MuJoCo layout, SI units, world frame):

* ``mass_matrix`` (nv, nv): joint-space inertia, armature included (kg m², kg m, kg).
* ``bias_forces`` (nv,): Coriolis + centrifugal + gravity generalized forces, no passive forces.
* ``gravity_forces`` (nv,): the bias forces at ``qvel = 0``.
* ``com`` (3,): whole-model centre of mass (world, m).
* ``fk_pos`` (nbody, 3), ``fk_quat`` (nbody, 4, wxyz): body frames in the world (body 0 = world).
* ``jacobian`` (nbody - 1, 6, nv): for bodies 1..nbody-1, [linear; angular] Jacobian of the
  body's centre of mass (MuJoCo's ``xipos``), both rows in world coordinates.

Models with tendons get more keys from MuJoCo C and MJX (:data:`TENDON_KEYS`; Pinocchio has
no tendons): ``tendon_length`` (ntendon,) ``ten_length``, ``tendon_jacobian`` (ntendon, nv)
``ten_J`` dense, ``tendon_velocity`` (ntendon,) ``ten_velocity``, ``passive_forces`` (nv,)
``qfrc_passive`` (joint and tendon springs and dampers) and, with actuators,
``actuator_moment`` (nu, nv) dense.

The actuation baselines (:func:`mujoco_actuation_baseline`,
:func:`mjx_actuation_baseline`) take a control ``ctrl`` (nu,) and activations ``act`` (na,)
too and return :data:`ACTUATION_KEYS`: ``actuator_force`` (nu,) (N m or N before the gear)
and ``qfrc_actuator`` (nv,).

Gravity always comes from ``opt.gravity``: a ``disableflags`` gravity bit in the model does not
change these baselines (they are then computed on a copy of the model with gravity on).

Pinocchio's free-flyer layout differs: configuration [position, quaternion xyzw], velocity
[linear (body frame), angular (body frame)]; its joint order may differ too (matched by name), and
hinge / slide coordinates are measured from MuJoCo's ``qpos0``. With ``v_mj = T v_pin``:
``M_pin = Tᵀ M_mj T``, ``J_pin = J_mj T`` and ``c_pin = Tᵀ (c_mj + M_mj Ṫ v_pin)``.
"""

from __future__ import annotations

from jaxsim.baselines.comparison import compare
from jaxsim.baselines.layout import (PinocchioLayout, bias_mujoco_to_pinocchio,
                                     bias_pinocchio_to_mujoco, mujoco_to_pinocchio_state,
                                     pinocchio_layout, pinocchio_to_mujoco_state, velocity_map,
                                     velocity_map_dot)
from jaxsim.baselines.mjx import (MJX_COMPILER_OPTIONS, import_mjx, mjx_actuation_baseline,
                                  mjx_baseline, mjx_baseline_program)
from jaxsim.baselines.mujoco_c import (ACTUATION_KEYS, TENDON_KEYS, mujoco_actuation_baseline,
                                       mujoco_baseline, with_gravity)
from jaxsim.baselines.mujoco_coupled import (FD_STEP, mujoco_coupled_euler,
                                             mujoco_coupling_baseline)
from jaxsim.baselines.pinocchio import (pinocchio_baseline, pinocchio_model_from_mjmodel,
                                        urdf_with_inertias)

__all__ = [
    "ACTUATION_KEYS", "FD_STEP", "MJX_COMPILER_OPTIONS", "PinocchioLayout", "TENDON_KEYS",
    "bias_mujoco_to_pinocchio", "bias_pinocchio_to_mujoco", "compare", "import_mjx",
    "mjx_actuation_baseline", "mjx_baseline", "mjx_baseline_program",
    "mujoco_actuation_baseline", "mujoco_baseline", "mujoco_coupled_euler",
    "mujoco_coupling_baseline", "mujoco_to_pinocchio_state", "pinocchio_baseline",
    "pinocchio_layout", "pinocchio_model_from_mjmodel", "pinocchio_to_mujoco_state",
    "urdf_with_inertias", "velocity_map", "velocity_map_dot", "with_gravity",
]
