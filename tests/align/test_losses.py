"""Alignment losses against a float64 numpy reference written from the paper's equations.

The reference below uses explicit Python loops over frames (Eq. 3.6, 3.7, loss1, loss2, index,
loss3 of the paper) and works on truncated, unpadded sequences; it shares no code with
`cia_jax.align.losses`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax.align import losses

TOL = dict(rtol=2e-4, atol=2e-5)  # float32 JAX vs float64 reference


def _cos(u, v):
    return float(np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v)))


def _alpha_row(zi_m, z_j, t):
    """Eq. 3.7 for one frame m: probabilities over the N frames of z_j."""
    e = [math.exp(_cos(zi_m, z_j[n]) / t) for n in range(len(z_j))]
    s = sum(e)
    return [x / s for x in e]


def ref_tcc(z_i, z_j, t):
    total = 0.0
    for m in range(len(z_i)):
        a = _alpha_row(z_i[m], z_j, t)
        z_hat = sum(a[n] * z_j[n] for n in range(len(z_j)))  # Eq. 3.6
        logits = [_cos(z_hat, z_i[k]) / t for k in range(len(z_i))]
        den = sum(math.exp(x) for x in logits)
        total += -math.log(math.exp(logits[m]) / den)  # Eq. loss1, one-hot y at m
    return total / len(z_i)


def ref_hic(z_i, z_j, z_a, z_o, t):
    total = 0.0
    for m in range(len(z_i)):
        sims = [_cos(z_i[m], z_j[n]) for n in range(len(z_j))]
        n_star = int(np.argmax(sims))
        num = math.exp(sims[n_star] / t)
        sum_neg = 0.0
        for k in range(len(z_i)):  # frames of i except m
            if k != m:
                sum_neg += math.exp(_cos(z_i[m], z_i[k]) / t)
        for k in range(len(z_j)):  # frames of j except the positive
            if k != n_star:
                sum_neg += math.exp(_cos(z_i[m], z_j[k]) / t)
        sum_a = sum(math.exp(_cos(z_i[m], z_a[k]) / t) for k in range(len(z_a)))
        sum_o = sum(math.exp(_cos(z_i[m], z_o[k]) / t) for k in range(len(z_o)))
        total += -math.log(num / (sum_neg + sum_a + sum_o))
    return total / len(z_i)


def ref_mon(z_i, z_j, t):
    mi = []
    for m in range(len(z_i)):
        a = _alpha_row(z_i[m], z_j, t)
        mi.append(sum((k + 1) * a[k] for k in range(len(z_j))))  # Eq. index, k = 1..N
    s = sum(mi[m - 1] - mi[m] for m in range(1, len(z_i)))
    return max(s / (len(z_i) - 1), 0.0)  # Eq. loss3, sigma = ReLU


def _pair(seed, m=7, n=5, d=6):
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(k, d)) for k in (m, n, m, m)]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("t", [0.1, 0.5])
def test_against_reference_unequal_lengths(seed, t):
    z_i, z_j, z_a, z_o = _pair(seed)
    f32 = [jnp.asarray(x, jnp.float32) for x in (z_i, z_j, z_a, z_o)]
    np.testing.assert_allclose(losses.tcc_loss(f32[0], f32[1], t), ref_tcc(z_i, z_j, t), **TOL)
    np.testing.assert_allclose(losses.hic_loss(*f32, t), ref_hic(z_i, z_j, z_a, z_o, t), **TOL)
    np.testing.assert_allclose(
        losses.monotonic_loss(f32[0], f32[1], t), ref_mon(z_i, z_j, t), **TOL
    )
    total, parts = losses.total_loss(*f32, t)
    want = (
        0.3 * ref_tcc(z_i, z_j, t)
        + 0.6 * ref_hic(z_i, z_j, z_a, z_o, t)
        + 0.01 * ref_mon(z_i, z_j, t)
    )
    np.testing.assert_allclose(total, want, **TOL)
    np.testing.assert_allclose(parts["tcc"], ref_tcc(z_i, z_j, t), **TOL)


def test_monotonic_nonzero_on_reversed_sequence():
    # z_j is z_i reversed in time: the matching index decreases and the loss is positive.
    rng = np.random.default_rng(3)
    z_i = rng.normal(size=(6, 4))
    z_j = z_i[::-1].copy()
    got = float(losses.monotonic_loss(jnp.asarray(z_i), jnp.asarray(z_j), 0.1))
    want = ref_mon(z_i, z_j, 0.1)
    assert want > 0.1
    np.testing.assert_allclose(got, want, **TOL)


@pytest.mark.parametrize("seed", [4, 5])
def test_masked_equals_truncated(seed):
    m_real, n_real, m_pad, n_pad = 6, 4, 9, 8
    rng = np.random.default_rng(seed)
    z = [rng.normal(size=(k, 5)) for k in (m_pad, n_pad, m_pad, m_pad)]
    mask_i = np.arange(m_pad) < m_real
    mask_j = np.arange(n_pad) < n_real
    zi, zj, za, zo = (jnp.asarray(x, jnp.float32) for x in z)
    kw = dict(mask_i=jnp.asarray(mask_i), mask_j=jnp.asarray(mask_j))
    tr = [z[0][:m_real], z[1][:n_real], z[2][:m_real], z[3][:m_real]]
    np.testing.assert_allclose(
        losses.tcc_loss(zi, zj, 0.1, **kw), ref_tcc(tr[0], tr[1], 0.1), **TOL
    )
    np.testing.assert_allclose(losses.hic_loss(zi, zj, za, zo, 0.1, **kw), ref_hic(*tr, 0.1), **TOL)
    np.testing.assert_allclose(
        losses.monotonic_loss(zi, zj, 0.1, **kw), ref_mon(tr[0], tr[1], 0.1), **TOL
    )
    # Holes in the middle of the masks equal removing those frames.
    hole_i = np.ones(m_pad, bool)
    hole_i[[2, 5]] = False
    hole_j = np.ones(n_pad, bool)
    hole_j[[0, 6]] = False
    kw = dict(mask_i=jnp.asarray(hole_i), mask_j=jnp.asarray(hole_j))
    tr = [z[0][hole_i], z[1][hole_j], z[2][hole_i], z[3][hole_i]]
    _, parts = losses.total_loss(zi, zj, za, zo, 0.1, **kw)
    np.testing.assert_allclose(parts["tcc"], ref_tcc(tr[0], tr[1], 0.1), **TOL)
    np.testing.assert_allclose(parts["hic"], ref_hic(*tr, 0.1), **TOL)
    np.testing.assert_allclose(parts["mon"], ref_mon(tr[0], tr[1], 0.1), **TOL)


def test_jit_vmap_grad_and_no_recompile():
    rng = np.random.default_rng(6)
    b, m, n, d = 3, 7, 5, 4
    zi, zj, za, zo = (jnp.asarray(rng.normal(size=(b, k, d)), jnp.float32) for k in (m, n, m, m))
    mask_i = jnp.asarray(np.arange(m)[None] < np.array([7, 5, 6])[:, None])
    mask_j = jnp.asarray(np.arange(n)[None] < np.array([5, 3, 4])[:, None])

    def batch_loss(zi, zj, za, zo, mi, mj):
        f = lambda *a: losses.total_loss(*a[:4], 0.1, (0.3, 0.6, 0.01), a[4], a[5])[0]
        return jnp.mean(jax.vmap(f)(zi, zj, za, zo, mi, mj))

    step = jax.jit(jax.value_and_grad(batch_loss, argnums=(0, 1, 2, 3)))
    val, grads = step(zi, zj, za, zo, mask_i, mask_j)
    want = np.mean(
        [
            0.3
            * ref_tcc(
                np.asarray(zi[k])[: int(mask_i[k].sum())],
                np.asarray(zj[k])[: int(mask_j[k].sum())],
                0.1,
            )
            + 0.6
            * ref_hic(
                *(
                    np.asarray(x[k])[: int(mk.sum())]
                    for x, mk in (
                        (zi, mask_i[k]),
                        (zj, mask_j[k]),
                        (za, mask_i[k]),
                        (zo, mask_i[k]),
                    )
                ),
                0.1,
            )
            + 0.01
            * ref_mon(
                np.asarray(zi[k])[: int(mask_i[k].sum())],
                np.asarray(zj[k])[: int(mask_j[k].sum())],
                0.1,
            )
            for k in range(b)
        ]
    )
    np.testing.assert_allclose(val, want, **TOL)
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in grads)
    # Gradients are zero on padded frames.
    assert float(jnp.abs(grads[0][1, 5:]).max()) == 0.0
    # Gradient check against central finite differences of the float64 reference (one entry).
    eps = 1e-3
    base = np.asarray(zi[1], np.float64)[:5]
    zj1 = np.asarray(zj[1], np.float64)[:3]
    fd_fn = lambda x: ref_tcc(x, zj1, 0.1)
    plus, minus = base.copy(), base.copy()
    plus[2, 1] += eps
    minus[2, 1] -= eps
    fd = (fd_fn(plus) - fd_fn(minus)) / (2 * eps)
    g_tcc = jax.grad(lambda x: losses.tcc_loss(x, jnp.asarray(zj1, jnp.float32), 0.1))(
        jnp.asarray(base, jnp.float32)
    )
    np.testing.assert_allclose(g_tcc[2, 1], fd, rtol=2e-2, atol=2e-3)
    # A second call with the same shapes (new values) compiles nothing.
    step(zi + 1.0, zj, za, zo, mask_i, mask_j)
    assert step._cache_size() == 1


def test_zero_vectors_finite():
    z = jnp.zeros((5, 4))
    zj = jnp.zeros((3, 4)).at[1].set(1.0)
    fn = lambda a, b: losses.total_loss(a, b, a, a)[0]
    val, grads = jax.value_and_grad(fn, argnums=(0, 1))(z, zj)
    assert bool(jnp.isfinite(val))
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in grads)


def test_total_shares_one_similarity_product():
    # The forward shares its similarity products among the three losses. autodiff: three
    # matrix products (z_i against all keys at once, alpha @ z_j, z_hat @ z_i^T); fused: one
    # product of z_i with each of its four partners (no concatenated copy of the inputs) and
    # two of alpha (alpha @ z_j, the cycle back alpha @ P_ij^T); the matching index is a
    # reduction in both.
    rng = np.random.default_rng(7)
    z = [jnp.asarray(rng.normal(size=(k, 8)), jnp.float32) for k in (6, 5, 6, 6)]
    for impl, count in (("autodiff", 3), ("fused", 6)):
        hlo = jax.jit(lambda *a, impl=impl: losses.total_loss(*a, impl=impl)[0]).lower(*z)
        assert hlo.as_text().count("stablehlo.dot_general") == count, impl


def _ref_total(zi, zj, za, zo, t, w=(0.3, 0.6, 0.01)):
    return w[0] * ref_tcc(zi, zj, t) + w[1] * ref_hic(zi, zj, za, zo, t) + w[2] * ref_mon(zi, zj, t)


def test_fused_backward_matches_autodiff_and_finite_differences():
    # The hand-derived backward of impl="fused" (custom_vjp) against JAX's reverse mode through
    # the forward pass, on padded pairs under vmap, gradients w.r.t. all four embeddings and
    # the temperature; and one entry of each against central differences of the float64
    # reference on the truncated pair.
    rng = np.random.default_rng(11)
    b, m, n, d = 3, 7, 5, 4
    zs = [jnp.asarray(rng.normal(size=(b, k, d)), jnp.float32) for k in (m, n, m, m)]
    mask_i = jnp.asarray(np.arange(m)[None] < np.array([7, 5, 6])[:, None])
    mask_j = jnp.asarray(np.arange(n)[None] < np.array([5, 3, 4])[:, None])

    def batch(impl):
        def f(zi, zj, za, zo, t):
            one = lambda *a: losses.total_loss(*a[:4], t, (0.3, 0.6, 0.01), a[4], a[5], impl=impl)
            loss, parts = jax.vmap(one)(zi, zj, za, zo, mask_i, mask_j)
            return jnp.sum(loss) + 0.1 * jnp.sum(parts["mon"]), loss

        return jax.jit(jax.value_and_grad(f, argnums=(0, 1, 2, 3, 4), has_aux=True))

    (v_a, loss_a), g_a = batch("autodiff")(*zs, 0.1)
    (v_f, loss_f), g_f = batch("fused")(*zs, 0.1)
    np.testing.assert_allclose(loss_f, loss_a, rtol=1e-5, atol=1e-6)
    for ga, gf in zip(g_a, g_f, strict=True):
        np.testing.assert_allclose(gf, ga, rtol=1e-4, atol=2e-6)
    assert float(jnp.abs(g_f[0][1, 5:]).max()) == 0.0 and float(jnp.abs(g_f[1][1, 3:]).max()) == 0.0
    # Central differences of the reference (pair 1: 5 frames of i, 3 of j).
    k, eps = 1, 1e-4
    tr = [np.asarray(z[k], np.float64)[:ln] for z, ln in zip(zs, (5, 3, 5, 5), strict=True)]
    for arg, (row, col) in ((0, (2, 1)), (1, (1, 3)), (2, (4, 0)), (3, (0, 2))):
        plus = [x.copy() for x in tr]
        minus = [x.copy() for x in tr]
        plus[arg][row, col] += eps
        minus[arg][row, col] -= eps
        fd = (_ref_total(*plus, 0.1) - _ref_total(*minus, 0.1)) / (2 * eps)
        np.testing.assert_allclose(float(g_f[arg][k, row, col]), fd, rtol=2e-2, atol=2e-3)
    fd_t = (_ref_total(*tr, 0.1 + eps) - _ref_total(*tr, 0.1 - eps)) / (2 * eps)
    g_t_one = jax.grad(
        lambda t: losses.total_loss(
            *(z[k] for z in zs), t, mask_i=mask_i[k], mask_j=mask_j[k], impl="fused"
        )[0]
    )(0.1)
    np.testing.assert_allclose(float(g_t_one), fd_t, rtol=2e-2, atol=2e-3)


def test_total_loss_impl_errors():
    z = jnp.ones((4, 3))
    with pytest.raises(ValueError, match="impl must be"):
        losses.total_loss(z, z, z, z, impl="cuda")
    with pytest.raises(ValueError, match="z_i's length 4"):
        losses.total_loss(z, z, z[:3], z, impl="fused")


def test_auto_impl_follows_the_table():
    # impl="auto" reads the per-backend table (each entry names the measurement behind it);
    # an unlisted backend gets "autodiff"; on this backend auto equals the table's choice.
    assert losses.auto_impl("cpu") == losses.AUTO_IMPL["cpu"][0]
    assert losses.auto_impl("no-such-backend") == "autodiff"
    assert all(impl in ("fused", "autodiff") and why for impl, why in losses.AUTO_IMPL.values())
    z_i, z_j, z_a, z_o = _pair(12)
    f32 = [jnp.asarray(x, jnp.float32) for x in (z_i, z_j, z_a, z_o)]
    total, _ = losses.total_loss(*f32, 0.1)
    np.testing.assert_allclose(total, _ref_total(z_i, z_j, z_a, z_o, 0.1), **TOL)
    grad = lambda impl: jax.grad(lambda zi: losses.total_loss(zi, *f32[1:], 0.1, impl=impl)[0])
    np.testing.assert_allclose(
        grad("auto")(f32[0]), grad(losses.auto_impl())(f32[0]), rtol=1e-6, atol=1e-7
    )


@pytest.mark.parametrize("impl", ["autodiff", "fused"])
def test_object_negatives_mask_equals_dropping_those_frames(impl):
    """`mask_object` leaves the masked object-augmented frames out of HIC's denominator: the
    reference on the object copy's kept frames alone; gradients of both impls agree, and a
    masked frame gets none."""
    z_i, z_j, z_a, z_o = _pair(4)
    keep = np.array([False, False, True, False, True, True, True])
    f32 = [jnp.asarray(x, jnp.float32) for x in (z_i, z_j, z_a, z_o)]
    t = 0.2
    want = _ref_total(z_i, z_j, z_a, z_o[keep], t)
    total, parts = losses.total_loss(*f32, t, impl=impl, mask_object=jnp.asarray(keep))
    np.testing.assert_allclose(total, want, **TOL)
    np.testing.assert_allclose(parts["hic"], ref_hic(z_i, z_j, z_a, z_o[keep], t), **TOL)
    hic = losses.hic_loss(*f32, t, mask_object=jnp.asarray(keep))
    np.testing.assert_allclose(hic, ref_hic(z_i, z_j, z_a, z_o[keep], t), **TOL)

    def f(impl_):
        fn = lambda *z: losses.total_loss(*z, t, impl=impl_, mask_object=jnp.asarray(keep))[0]
        return jax.grad(fn, argnums=(0, 1, 2, 3))(*f32)

    got, ref = f(impl), f("autodiff")
    for g, r in zip(got, ref, strict=True):
        np.testing.assert_allclose(g, r, rtol=1e-4, atol=2e-6)
    assert float(jnp.abs(got[3][~keep]).max()) == 0.0
