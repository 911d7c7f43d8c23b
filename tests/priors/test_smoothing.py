import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.signal import savgol_filter

from cia_jax.priors.smoothing import savgol_smooth


@pytest.mark.parametrize(
    "window,order,n,axis",
    [(5, 2, 40, 0), (9, 3, 64, 0), (11, 4, 11, 1), (7, 0, 25, 1), (3, 1, 9, 0)],
)
def test_equals_scipy_interp(window, order, n, axis):
    rng = np.random.default_rng(window * 10 + order)
    shape = (n, 3, 2) if axis == 0 else (4, n)
    x = rng.normal(size=shape) * 3 + np.linspace(0, 5, n).reshape(
        [-1 if i == axis else 1 for i in range(len(shape))]
    )
    ref = savgol_filter(x, window, order, axis=axis, mode="interp")
    got = np.asarray(
        jax.jit(savgol_smooth, static_argnums=(1, 2, 3))(
            jnp.asarray(x, jnp.float32), window, order, axis
        )
    )
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5 * np.abs(ref).max())


def test_bad_arguments():
    x = jnp.zeros((5, 2))
    with pytest.raises(ValueError, match="odd"):
        savgol_smooth(x, 4, 2)
    with pytest.raises(ValueError, match="polyorder"):
        savgol_smooth(x, 5, 5)
    with pytest.raises(ValueError, match="fewer than window_length"):
        savgol_smooth(x, 7, 2)


@pytest.mark.parametrize("window,order", [(9, 2), (5, 3), (3, 1)])
def test_padded_equals_scipy_on_every_valid_length(window, order):
    """One compiled function (traced `length`) filters the first `length` samples of a padded
    array exactly as scipy filters the cropped one, and leaves the padding alone."""
    from cia_jax.priors.smoothing import savgol_smooth_padded

    rng = np.random.default_rng(window + order)
    x = (rng.normal(size=(40, 4)) + np.linspace(0, 3, 40)[:, None]).astype(np.float32)
    f = jax.jit(lambda x, n: savgol_smooth_padded(x, n, window, order))
    for n in (window, window + 1, 17, 39, 40):
        got = np.asarray(f(jnp.asarray(x), jnp.int32(n)))
        ref = savgol_filter(x[:n].astype(np.float64), window, order, axis=0, mode="interp")
        np.testing.assert_allclose(got[:n], ref, rtol=1e-5, atol=1e-5 * np.abs(ref).max())
        np.testing.assert_array_equal(got[n:], x[n:])
    assert f._cache_size() == 1
