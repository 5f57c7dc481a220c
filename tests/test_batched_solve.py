"""The physics step's solve (``jaxsim.spd`` method ``"step"``: off CUDA, LAPACK calls of at
most LAPACK_CHUNK matrices on a vmapped batch): the same numbers as one LAPACK call, in
the physics step and its gradient, and a batch sharded over two CPU devices (which one
LAPACK call on the whole batch deadlocks) equal to one device."""

import os
import re
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim import dynamics, integrate, kinematics, spd

BIG = 16


def _spd(rng, batch, n):
    A = rng.normal(size=(batch, n, n))
    return A @ np.swapaxes(A, 1, 2) + n * np.eye(n), rng.normal(size=(batch, n))


@pytest.mark.parametrize("batch", [1, 5, 16, 17, 64])
def test_step_method_equals_one_lapack_call_in_calls_of_at_most_eight(batch):
    """Off CUDA, ``"step"`` on a vmapped batch gives LAPACK's numbers exactly (factor,
    solve, factored solve), and its lowered program makes LAPACK calls of at most
    LAPACK_CHUNK matrices."""
    if jax.default_backend() == "gpu":
        pytest.skip("off-CUDA dispatch")
    rng = np.random.default_rng(batch)
    M, b = _spd(rng, batch, 27)
    M, b = jnp.asarray(M, jnp.float32), jnp.asarray(b, jnp.float32)
    step = jax.jit(jax.vmap(lambda M, b: spd.factor_solve(M, b, "step")))
    x, L = step(M, b)
    x_ref, L_ref = jax.jit(jax.vmap(lambda M, b: spd.factor_solve(M, b, "cholesky")))(M, b)
    np.testing.assert_array_equal(x, x_ref)
    np.testing.assert_array_equal(L, L_ref)
    y = jax.jit(jax.vmap(lambda L, b: spd.factored_solve(L, b, "step")))(L, b)
    np.testing.assert_array_equal(y, jax.jit(jax.vmap(
        lambda L, b: spd.factored_solve(L, b, "cholesky")))(L, b))
    np.testing.assert_allclose(np.asarray(x), np.linalg.solve(
        np.asarray(M, np.float64), np.asarray(b, np.float64)[..., None])[..., 0], rtol=1e-4,
        atol=1e-6)
    hlo = step.lower(M, b).as_text()
    calls = re.findall(r"custom_call @(\w*potrf\w*)\(%[^)]*\) .*?: \(tensor<([\dx]*)x27x27", hlo)
    assert calls, hlo[:2000]
    assert all(int(shape.split("x")[0] if shape else 1) <= spd.LAPACK_CHUNK
               for _, shape in calls), calls
    np.testing.assert_array_equal(jax.jit(lambda M, b: spd.solve(M, b, "step"))(M[0], b[0]),
                                  x_ref[0])


@pytest.fixture(scope="module")
def standing_batch():
    """MJX's humanoid in our float32 set-up with BIG perturbed standing states, and the
    implicit step's matrix shift and forces at them."""
    from jaxsim.bench import standing
    from jaxsim.bench.workloads import ours_setup, ours_source
    from jaxsim.load import load_mjmodel

    source, points = ours_source("mjx-humanoid")
    mjm = load_mjmodel(source).mjmodel
    _, model, scene, _ = ours_setup(source, dtype=jnp.float32, points=points)
    q0, v0 = standing.start_states(mjm, BIG, 0.05, seed=3)
    return model, scene, mjm, jnp.asarray(q0, jnp.float32), jnp.asarray(v0, jnp.float32)


def _implicit_accelerations(model, scene, method):
    """``q̈`` of the implicit step's solve (``M + h B + h² K``) at one state, by ``method``."""
    h = 5e-3

    def one(qpos, qvel):
        st = integrate.initial_state(model, scene, qpos, qvel)
        kin = kinematics.forward_kinematics(model, st.qpos)
        ctrl = jnp.zeros(model.topo.nu, qpos.dtype)
        qfrc, ext, _, cout = integrate.applied_forces(model, scene, st, ctrl, kin, h)
        slopes = integrate.force_slopes(model, scene, st, kin, cout, ctrl, h)
        return dynamics.forward_dynamics(model, kin, st.qvel,
                                         qfrc - h * slopes.stiffness_times(st.qvel), ext,
                                         method=method, inertia_shift=slopes.inertia_shift(h))

    return one


def test_step_accelerations_equal_lapack_in_float32(standing_batch):
    """The implicit step's accelerations (``M + h B + h² K``) on a batch of BIG robots
    are LAPACK's to the bit in float32, and within 1e-5 of their norm of the float64
    solve."""
    model, scene, _, q, v = standing_batch
    acc = np.asarray(jax.jit(jax.vmap(_implicit_accelerations(model, scene, "step")))(q, v))
    ref = np.asarray(jax.jit(jax.vmap(_implicit_accelerations(model, scene, "cholesky")))(q, v))
    np.testing.assert_array_equal(acc, ref)
    m64 = jax.tree_util.tree_map(
        lambda x: x.astype(jnp.float64) if jnp.issubdtype(x.dtype, jnp.floating) else x,
        (model, scene))
    exact = np.asarray(jax.jit(jax.vmap(_implicit_accelerations(*m64, "cholesky")))(
        q.astype(jnp.float64), v.astype(jnp.float64)))
    scale = np.linalg.norm(exact, axis=1)
    assert np.all(np.linalg.norm(acc - exact, axis=1) <= 1e-5 * scale)


def test_step_solve_gradients_match_lapack(standing_batch):
    """The reverse-mode gradient through the batch's forward dynamics (the chunked calls
    inside the implicit-function derivative rule) equals LAPACK's, float64."""
    model, scene, _, q, v = standing_batch
    m64 = jax.tree_util.tree_map(
        lambda x: x.astype(jnp.float64) if jnp.issubdtype(x.dtype, jnp.floating) else x,
        model)
    q, v = q.astype(jnp.float64), v.astype(jnp.float64)

    def loss(method):
        def f(qfrc):
            def one(qpos, qvel, tau):
                kin = kinematics.forward_kinematics(m64, qpos)
                return dynamics.forward_dynamics(m64, kin, qvel, tau, method=method)
            return jnp.sum(jnp.sin(jax.vmap(one)(q, v, qfrc)))
        return jax.jit(jax.grad(f))

    tau = jnp.asarray(np.random.default_rng(1).normal(size=v.shape))
    np.testing.assert_allclose(np.asarray(loss("step")(tau)), np.asarray(loss("cholesky")(tau)),
                               rtol=1e-9, atol=1e-12)


def test_standing_batch_sharded_over_two_cpu_devices_equals_one_device(tmp_path):
    """``jaxsim bench``'s sharded rows: a batch of 64 split over two CPU devices (one XLA
    device per core; with one LAPACK call per step on each device's 32 this deadlocks)
    runs and gives the same final states as on one device."""
    script = textwrap.dedent("""
        import numpy as np, jax, jax.numpy as jnp
        from jaxsim.bench import standing
        from jaxsim.bench.workloads import ours_setup, ours_source
        from jaxsim.load import load_mjmodel
        assert jax.local_device_count() == 2
        source, points = ours_source("mjx-humanoid")
        mjm = load_mjmodel(source).mjmodel
        _, model, scene, _ = ours_setup(source, dtype=jnp.float32, points=points)
        assert standing.device_counts(64) == (1, 2) and standing.device_counts(1) == (1,)
        q0, v0 = standing.start_states(mjm, 64, 0.05, seed=3)
        args = (jnp.asarray(q0, jnp.float32), jnp.asarray(v0, jnp.float32))
        pd = standing.pd_controller(mjm)
        outs = [standing.ours_standing_fn(model, scene, pd, 20, 5e-3, "implicit", d)(*args)
                for d in (1, 2)]
        assert len(outs[1][0].sharding.device_set) == 2
        np.testing.assert_allclose(np.asarray(outs[1][0]), np.asarray(outs[0][0]),
                                   rtol=0, atol=1e-6)
        assert not np.any(np.asarray(outs[1][1]))
        print("ok")
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=env, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stderr[-3000:]
