"""Monte Carlo core against published references and closed forms (JCGM 101:2008).

Tolerances: a published Monte Carlo figure carries the Monte Carlo error of its
own run and the rounding of its last printed digit; ours carries our Monte Carlo
error.  With SE the standard error of the statistic for our M, we allow
``4 * sqrt(SE_ours**2 + SE_ref**2) + half a unit of the last printed digit``
(SE_ref = SE_ours when the reference used the same M, SE_ref = 0 for a closed
form).  SE comes from large-sample formulas (mean: u/sqrt(M); quantile:
sqrt(q(1-q)/M)/f) where the density f is known, else from the spread of the
statistic over 10 sub-batches divided by sqrt(10) (the device of JCGM 101 7.9).
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import optimize, stats

from avcmm_drake.metrology.uncertainty import (
    adaptive_batch_size,
    coverage_interval,
    minimum_trials,
    monte_carlo,
    monte_carlo_simulation,
    numerical_tolerance,
)

M = 1_000_000


def additive(x):
    return x.sum(axis=1)


def gaussian4(rng, m):
    return rng.standard_normal((m, 4))


def rectangular4(rng, m):
    a = math.sqrt(3.0)  # standard deviation 1
    return rng.uniform(-a, a, (m, 4))


def batch_se(samples, statistic, batches=10):
    """Standard error of ``statistic`` at the full sample size from sub-batches."""
    parts = np.array_split(np.asarray(samples), batches)
    values = np.array([statistic(s) for s in parts])
    return values.std(ddof=1) / math.sqrt(batches)


def quantile_se(q, density, m):
    return math.sqrt(q * (1 - q) / m) / density


# ---------------------------------------------------------------- JCGM 101 9.2.2
def test_jcgm101_9_2_2_additive_gaussian():
    """JCGM 101:2008 9.2.2, Table 2: Y = X1+X2+X3+X4, Xi ~ N(0, 1).

    Published MCM (M = 10**6): y = 0.00, u(y) = 2.00, 95 % interval [-3.92, 3.92].
    """
    r = monte_carlo(additive, gaussian4, trials=M, seed=9221)
    se_y = 2.0 / math.sqrt(M)
    se_u = 2.0 / math.sqrt(2 * M)  # normal: sd of s is sigma / sqrt(2M)
    se_q = quantile_se(0.025, stats.norm.pdf(1.96) / 2.0, M)
    half = 0.005
    ref = math.sqrt(2.0)
    assert_allclose(r.y, 0.00, rtol=0, atol=4 * ref * se_y + half)
    assert_allclose(r.u, 2.00, rtol=0, atol=4 * ref * se_u + half)
    assert_allclose(r.interval, (-3.92, 3.92), rtol=0, atol=4 * ref * se_q + half)
    # and against the exact normal quantiles +-2 * 1.959964
    assert_allclose(r.interval, (-3.919928, 3.919928), rtol=0, atol=4 * se_q)
    assert r.trials == M and r.stable and r.mode == "a priori"


# ---------------------------------------------------------------- JCGM 101 9.2.3
def _irwin_hall4_quantile(prob):
    """Quantile of the sum of four U(-sqrt3, sqrt3) from the Irwin-Hall CDF (closed form)."""

    def cdf(t):  # Irwin-Hall n = 4 on [0, 4]
        return sum((-1) ** k * math.comb(4, k) * (t - k) ** 4 for k in range(int(t) + 1)) / 24

    t = optimize.brentq(lambda t: cdf(t) - prob, 0.0, 4.0, xtol=1e-14)
    return 2.0 * math.sqrt(3.0) * (t - 2.0)


def _irwin_hall4_pdf(y):
    t = y / (2.0 * math.sqrt(3.0)) + 2.0
    f = sum((-1) ** k * math.comb(4, k) * (t - k) ** 3 for k in range(int(t) + 1)) / 6
    return f / (2.0 * math.sqrt(3.0))


def test_jcgm101_9_2_3_additive_rectangular():
    """JCGM 101:2008 9.2.3, Table 3: four rectangular inputs, each of standard deviation 1.

    Published MCM (M = 10**6): u(y) = 2.00, 95 % interval [-3.88, 3.88]; the exact
    endpoints follow from the Irwin-Hall distribution.
    """
    r = monte_carlo(additive, rectangular4, trials=M, seed=9231)
    exact = _irwin_hall4_quantile(0.975)
    assert 3.875 < exact < 3.885  # the closed form itself rounds to the published 3.88
    se_q = quantile_se(0.025, _irwin_hall4_pdf(exact), M)
    assert_allclose(r.interval, (-3.88, 3.88), rtol=0, atol=4 * math.sqrt(2) * se_q + 0.005)
    assert_allclose(r.interval, (-exact, exact), rtol=0, atol=4 * se_q)
    kurtosis = 3.0 - 1.2 / 4  # sum of 4 rectangulars: excess kurtosis -1.2/4
    se_u = 2.0 * math.sqrt((kurtosis - 1.0) / (4 * M))
    assert_allclose(r.u, 2.0, rtol=0, atol=4 * se_u)


# ---------------------------------------------------------------- JCGM 101 9.3
def mass_model(x):
    """JCGM 101 9.3 eq (22): deviation of the conventional mass from 100 g, in kg."""
    m_rc, dm_rc, rho_a, rho_w, rho_r = x.T
    rho_a0 = 1.2  # kg/m3
    return (m_rc + dm_rc) * (1.0 + (rho_a - rho_a0) * (1.0 / rho_w - 1.0 / rho_r)) - 0.1


def mass_sampler(rng, m):
    """JCGM 101 9.3 Table 9, in SI (kg, kg/m3)."""
    return np.column_stack(
        [
            rng.normal(0.1, 0.050e-6, m),  # m_R,c: N(100 000.000 mg, (0.050 mg)^2)
            rng.normal(1.234e-6, 0.020e-6, m),  # dm_R,c: N(1.234 mg, (0.020 mg)^2)
            rng.uniform(1.10, 1.30, m),  # rho_a
            rng.uniform(7000.0, 9000.0, m),  # rho_W
            rng.uniform(7950.0, 8050.0, m),  # rho_R
        ]
    )


def test_jcgm101_9_3_mass_calibration():
    """JCGM 101:2008 9.3, Table 10 (MCM, M = 10**6): dm = 1.2341 mg, u = 0.0754 mg,
    shortest 95 % interval [1.0834, 1.3825] mg (width 0.2991 mg).

    The distribution is symmetric about 1.2340 mg, so the location of the shortest
    interval is poorly determined by any finite M (its width is flat there); we
    test its width and the well-determined symmetric interval.
    """
    r = monte_carlo(mass_model, mass_sampler, trials=M, seed=93, keep_samples=True)
    mg = 1e6
    s = r.samples * mg
    half = 0.00005
    ref = math.sqrt(2.0)
    assert_allclose(r.y * mg, 1.2341, rtol=0, atol=4 * ref * r.u * mg / math.sqrt(M) + half)
    se_u = batch_se(s, lambda v: v.std(ddof=1))
    assert_allclose(r.u * mg, 0.0754, rtol=0, atol=4 * ref * se_u + half)
    width = (r.shortest_interval[1] - r.shortest_interval[0]) * mg
    se_w = batch_se(s, lambda v: np.subtract(*coverage_interval(v, 0.95, "shortest")[::-1]))
    assert_allclose(width, 1.3825 - 1.0834, rtol=0, atol=4 * ref * se_w + 2 * half)
    se_low = batch_se(s, lambda v: coverage_interval(v, 0.95)[0])
    mid = 1.234  # exact centre of symmetry: E[(rho_a - rho_a0)] = 0
    half_width = (1.3825 - 1.0834) / 2
    assert_allclose(
        np.array(r.interval) * mg,
        (mid - half_width, mid + half_width),
        rtol=0,
        atol=4 * ref * se_low + 2 * half,
    )


# ---------------------------------------------------------------- y = ln x
def test_log_of_rectangular():
    """y = ln x, x ~ R(0.1, 1.1).  Figures of the issue (MCM): y = -0.665, u = 0.606,
    shortest 95 % interval [-1.895, 0.095]; closed forms: E[ln x] = [x ln x - x],
    E[ln^2 x] = [x ln^2 x - 2 x ln x + 2 x] over [0.1, 1.1], and since the density
    e^y of Y increases, the shortest interval is [ln(1.1 - 0.95), ln 1.1].
    """
    r = monte_carlo(
        lambda x: np.log(x[:, 0]), lambda g, m: g.uniform(0.1, 1.1, (m, 1)), trials=M, seed=5
    )

    def prim1(x):
        return x * math.log(x) - x

    def prim2(x):
        return x * math.log(x) ** 2 - 2 * x * math.log(x) + 2 * x

    mean = prim1(1.1) - prim1(0.1)
    u = math.sqrt(prim2(1.1) - prim2(0.1) - mean**2)
    lo, hi = math.log(0.15), math.log(1.1)
    se_y = u / math.sqrt(M)
    se_lo = quantile_se(0.05, 0.15, M)  # density of Y at ln 0.15 is 0.15
    assert_allclose(r.y, mean, rtol=0, atol=4 * se_y)
    assert_allclose(r.y, -0.665, rtol=0, atol=4 * se_y + 0.0005)
    assert_allclose(r.u, u, rtol=0, atol=4 * batch_se_log(u))
    assert_allclose(r.u, 0.606, rtol=0, atol=0.0005 + 4 * batch_se_log(u))
    assert_allclose(r.shortest_interval[0], lo, rtol=0, atol=4 * se_lo)
    assert_allclose(r.shortest_interval[0], -1.895, rtol=0, atol=4 * se_lo + 0.0005)
    # the upper end is the largest value: below ln 1.1 by O(1/M)
    assert hi - 1e-4 < r.shortest_interval[1] <= hi
    assert_allclose(r.shortest_interval[1], 0.095, rtol=0, atol=0.0005 + 1e-4)
    # the symmetric interval is the 2.5 % and 97.5 % quantiles: ln(0.125), ln(1.075)
    assert_allclose(
        r.interval,
        (math.log(0.125), math.log(1.075)),
        rtol=0,
        atol=4 * quantile_se(0.025, 0.125, M),
    )


def batch_se_log(u):
    """Large-sample SE of the sample standard deviation of ln x, x ~ R(0.1, 1.1)."""
    rng = np.random.default_rng(0)
    y = np.log(rng.uniform(0.1, 1.1, 200_000))
    kurt = stats.kurtosis(y, fisher=False)
    return u * math.sqrt((kurt - 1.0) / (4 * M))


# ---------------------------------------------------------------- building blocks
@pytest.mark.parametrize(
    ("p", "m", "low", "high"),
    [
        # M = 100 values 1..100, p = 0.9: q = 90, r = 5: [y_(5), y_(95)]
        (0.9, 100, 5.0, 95.0),
        # p = 0.95, M = 1000: q = 950, r = 25: [y_(25), y_(975)]
        (0.95, 1000, 25.0, 975.0),
        # p = 0.95, M = 999: q = floor(949.55) = 949, M - q = 50, r = 25: [y_(25), y_(974)]
        (0.95, 999, 25.0, 974.0),
        # p = 0.95, M = 1001: q = floor(951.45) = 951, M - q = 50, r = 25: [y_(25), y_(976)]
        (0.95, 1001, 25.0, 976.0),
        # p = 0.95, M = 1020: pM = 969 integer, M - q = 51 odd, r = 26: [y_(26), y_(995)]
        (0.95, 1020, 26.0, 995.0),
    ],
)
def test_symmetric_interval_order_statistics(p, m, low, high):
    """JCGM 101 7.7.1-7.7.2 order statistics on 1..M (shuffled to exercise the sort)."""
    values = np.random.default_rng(1).permutation(np.arange(1.0, m + 1.0))
    assert coverage_interval(values, p) == (low, high)


def test_shortest_interval_finds_dense_region_and_columns():
    values = np.array([0.0, 10.0, 10.1, 10.2, 10.3, 20.0, 30.0, 40.0])
    # M = 8, p = 0.5: q = 4; candidates [y_(r), y_(r+4)], r = 1..4; widths 10.3, 10, 19.8, 29.7
    assert coverage_interval(values, 0.5, "shortest") == (10.0, 20.0)
    both = coverage_interval(np.column_stack([values, -values]), 0.5, "shortest")
    assert_allclose(both[0], [10.0, -20.0], rtol=0, atol=0)
    assert_allclose(both[1], [20.0, -10.0], rtol=0, atol=0)


def test_shortest_interval_of_exponential_matches_closed_form():
    """Exponential(1): shortest 95 % interval is [0, -ln 0.05] (density decreasing)."""
    y = np.random.default_rng(3).exponential(1.0, 400_000)
    low, high = coverage_interval(y, 0.95, "shortest")
    se = quantile_se(0.95, 0.05, y.size)
    assert 0.0 <= low < 1e-4
    assert_allclose(high, -math.log(0.05), rtol=0, atol=4 * se)


@pytest.mark.parametrize(
    ("u", "n_dig", "delta"),
    [
        (1.0, 1, 0.5),  # 1 x 10^0
        (2.0, 1, 0.5),
        (9.4, 1, 0.5),
        (9.6, 1, 5.0),  # rounds to 1 x 10^1
        (0.0165, 2, 0.0005),  # 16 x 10^-3
        (0.0998, 2, 0.005),  # rounds to 10 x 10^-2
        (0.075, 2, 0.0005),  # JCGM 101 9.3 at n_dig = 2: 75 x 10^-3 mg
        (3.0e-7, 2, 5e-9),  # 30 x 10^-8 m
        (0.0, 2, 0.0),
    ],
)
def test_numerical_tolerance_table(u, n_dig, delta):
    """JCGM 101 7.9.2 / thesis eq 4.46: u = c x 10^l with n_dig-digit c, delta = 10^l / 2."""
    assert_allclose(numerical_tolerance(u, n_dig), delta, rtol=1e-12, atol=0)


def test_numerical_tolerance_vectorised():
    assert_allclose(numerical_tolerance([1.0, 0.0165], 2), [0.05, 0.0005], rtol=1e-12, atol=0)


@pytest.mark.parametrize(
    ("p", "batch"), [(0.95, 10_000), (0.99, 10_000), (0.9, 10_000), (0.999, 100_000)]
)
def test_adaptive_batch_size(p, batch):
    """Thesis eq 4.47-4.48: M = max(J, 10^4), J = ceil(100 / (1 - p))."""
    assert adaptive_batch_size(p) == batch


def test_adaptive_batch_size_exact_j():
    # p = 0.9975: J = ceil(40 000) = 40 000 exactly (not 40 001 from rounding)
    assert adaptive_batch_size(0.9975) == 40_000


def test_minimum_trials_is_the_smallest_that_works():
    for p in (0.5, 0.9, 0.95, 0.99):
        m = minimum_trials(p)
        coverage_interval(np.arange(float(m)), p)  # works
        with pytest.raises(ValueError, match="coverage interval needs at least"):
            coverage_interval(np.arange(float(m - 1)), p)


def test_vector_model_covariance_and_correlation():
    """y1 = x1, y2 = x1 + x2 with x ~ N(0, I): covariance [[1, 1], [1, 2]], rho = 1/sqrt2."""
    r = monte_carlo(
        lambda x: np.column_stack([x[:, 0], x[:, 0] + x[:, 1]]),
        lambda g, m: g.standard_normal((m, 2)),
        trials=200_000,
        seed=11,
        keep_samples=True,
    )
    m = r.trials
    assert r.measurands == 2
    assert r.samples.shape == (m, 2)
    assert_allclose(r.covariance, np.cov(r.samples, rowvar=False), rtol=1e-12, atol=0)
    rho = 1 / math.sqrt(2)
    assert_allclose(r.correlation[0, 1], rho, rtol=0, atol=4 * (1 - rho**2) / math.sqrt(m))
    assert_allclose(np.diag(r.correlation), [1.0, 1.0], rtol=0, atol=1e-15)
    assert_allclose(r.u, [1.0, math.sqrt(2.0)], rtol=0, atol=4 * math.sqrt(2.0 / (2 * m)))
    low, high = r.interval
    assert low.shape == high.shape == (2,)
    z = stats.norm.ppf(0.975)
    se = quantile_se(0.025, stats.norm.pdf(z), m)
    assert_allclose(high, [z, z * math.sqrt(2)], rtol=0, atol=4 * se * math.sqrt(2))


def test_one_column_model_is_a_vector_of_one():
    r = monte_carlo(
        lambda x: x[:, :1] * 2.0, lambda g, m: g.standard_normal((m, 1)), trials=5000, seed=1
    )
    assert r.measurands == 1 and r.y.shape == (1,) and r.covariance.shape == (1, 1)


def test_constant_model_has_zero_uncertainty():
    r = monte_carlo(lambda x: np.full(x.shape[0], 3.5), gaussian4, trials=1000, seed=1)
    assert r.y == 3.5 and r.u == 0.0 and r.interval == (3.5, 3.5)


def test_samples_are_read_only_and_optional():
    r = monte_carlo(additive, gaussian4, trials=1000, seed=1)
    assert r.samples is None
    r = monte_carlo(additive, gaussian4, trials=1000, seed=1, keep_samples=True)
    with pytest.raises(ValueError, match="read-only"):
        r.samples[0] = 1.0
    assert_allclose(r.y, r.samples.mean(), rtol=1e-13, atol=0)
    assert_allclose(r.u, r.samples.std(ddof=1), rtol=1e-13, atol=0)


# ---------------------------------------------------------------- bad input
def _ok_model(x):
    return x.sum(axis=1)


def _ok_sampler(g, m):
    return g.standard_normal((m, 2))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(p=0.0, trials=100), "p=0.0 must lie in the open interval (0, 1)"),
        (dict(p=1.0, trials=100), "p=1.0 must lie"),
        (dict(p=1.5, trials=100), "p=1.5 must lie"),
        (dict(p=-0.1, trials=100), "p=-0.1 must lie"),
        (dict(p=True, trials=100), "p=True must lie"),
        (dict(p="0.95", trials=100), "p='0.95' must lie"),
        (dict(trials=0), "trials=0 must be an integer >= 1"),
        (dict(trials=-5), "trials=-5 must be an integer >= 1"),
        (dict(trials=2.5), "trials=2.5 must be an integer"),
        (dict(trials=10), "trials=10 is too few for a 95 % coverage interval; need at least 11"),
        (dict(n_dig=0), "n_dig=0 must be an integer >= 1"),
        (dict(n_dig=1.5), "n_dig=1.5 must be an integer >= 1"),
        (dict(), "give exactly one of trials= .* got trials=None, n_dig=None"),
        (dict(trials=100, n_dig=2), "give exactly one of trials= .* got trials=100, n_dig=2"),
        (dict(n_dig=1, max_trials=15_000), "max_trials=15000 must allow at least two batches"),
        (dict(n_dig=1, max_trials=0), "max_trials=0 must be an integer >= 1"),
        (dict(trials=100, chunk=0), "chunk=0 must be an integer >= 1"),
        (dict(trials=100, workers=0), "workers=0 must be an integer >= 1"),
        (dict(n_dig=1, adaptive_interval="median"), "adaptive_interval='median' must be"),
    ],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message) if ".*" not in message else message):
        monte_carlo(_ok_model, _ok_sampler, **kwargs)


@pytest.mark.parametrize(
    ("model", "sampler", "message"),
    [
        (
            lambda x: np.where(x[:, 0] > 2.5, np.nan, x[:, 0]),
            _ok_sampler,
            r"model returned nan for trial \d+ \(inputs .*\); every trial must give finite",
        ),
        (
            lambda x: np.where(x[:, 0] > 0, np.inf, x[:, 0]),
            _ok_sampler,
            r"model returned inf for trial",
        ),
        (
            lambda x: x[:, :, None] * np.ones(2),
            _ok_sampler,
            re.escape("model returned shape (1000, 2, 2) for inputs of shape (1000, 2)"),
        ),
        (
            lambda x: x[1:, 0],
            _ok_sampler,
            re.escape("model returned shape (999,) for inputs of shape (1000, 2); expected"),
        ),
        (
            _ok_model,
            lambda g, m: g.standard_normal(m),
            re.escape("sampler returned shape (1000,) for 1000 trials; expected (1000, N)"),
        ),
        (
            _ok_model,
            lambda g, m: g.standard_normal((m - 1, 2)),
            re.escape("sampler returned shape (999, 2) for 1000 trials"),
        ),
    ],
)
def test_bad_model_or_sampler(model, sampler, message):
    with pytest.raises(ValueError, match=message):
        monte_carlo(model, sampler, trials=5000, seed=4)


def test_shape_change_between_chunks_is_caught():
    calls = []

    def sampler(g, m):
        calls.append(m)
        return g.standard_normal((m, 2 if len(calls) == 1 else 3))

    with pytest.raises(ValueError, match="sampler returned 3 inputs per trial in chunk 1"):
        monte_carlo(_ok_model, sampler, trials=3000, seed=1)

    def model(x):
        model.n += 1
        return x if model.n > 1 else x[:, 0]

    model.n = 0
    with pytest.raises(ValueError, match=r"model returned shape \(1000, 2\) in chunk 1"):
        monte_carlo(model, _ok_sampler, trials=3000, seed=1)


def test_not_callable():
    with pytest.raises(TypeError, match="model=3 must be callable"):
        monte_carlo(3, _ok_sampler, trials=100)
    with pytest.raises(TypeError, match="sampler=None must be callable"):
        monte_carlo(_ok_model, None, trials=100)


def test_bad_coverage_interval_input():
    with pytest.raises(ValueError, match="kind='middle' must be 'symmetric' or 'shortest'"):
        coverage_interval(np.arange(100.0), 0.9, kind="middle")
    with pytest.raises(ValueError, match="values contains NaN or inf"):
        coverage_interval(np.r_[np.arange(99.0), np.nan], 0.9)
    with pytest.raises(ValueError, match=re.escape("values must have shape (M,) or (M, k)")):
        coverage_interval(np.zeros((10, 2, 2)), 0.9)
    with pytest.raises(ValueError, match="n_dig=0 must be an integer >= 1"):
        numerical_tolerance(1.0, 0)
    with pytest.raises(ValueError, match="u=-1.0 must be finite and >= 0"):
        numerical_tolerance(-1.0, 1)


# ---------------------------------------------------------------- simulate(rng, m)
def test_simulation_form_equals_model_and_sampler():
    """monte_carlo_simulation(lambda rng, m: model(sampler(rng, m))) is the same run."""
    a = monte_carlo(mass_model, mass_sampler, n_dig=2, seed=12, keep_samples=True)
    b = monte_carlo_simulation(
        lambda rng, m: mass_model(mass_sampler(rng, m)), n_dig=2, seed=12, keep_samples=True
    )
    np.testing.assert_array_equal(a.samples, b.samples)
    assert (a.trials, a.stable, a.interval) == (b.trials, b.stable, b.interval)


@pytest.mark.parametrize(
    ("simulate", "message"),
    [
        (lambda g, m: g.standard_normal(m + 1), r"simulate returned shape \(1001,\) for m=1000"),
        (lambda g, m: np.full(m, np.nan), r"simulate returned nan for trial 0; every trial"),
    ],
)
def test_bad_simulation(simulate, message):
    with pytest.raises(ValueError, match=message):
        monte_carlo_simulation(simulate, trials=2000, seed=1)


def test_simulation_not_callable():
    with pytest.raises(TypeError, match="simulate=1 must be callable"):
        monte_carlo_simulation(1, trials=100)


def test_counts_returned_with_the_chunks_are_summed_over_the_evaluated_chunks():
    # a simulate may return ChunkValues(values, counts); the result sums the counts of every chunk it
    # evaluated (3 chunks of 1000 for 2500 trials; the partly used last chunk counts once), the values are
    # those of the plain simulate, bit for bit, and a threaded run counts the same
    from avcmm_drake.metrology.uncertainty import ChunkValues

    def plain(rng, m):
        return rng.normal(0.0, 1.0, m)

    def counted(rng, m):
        x = plain(rng, m)
        return ChunkValues(x, {"chunks": 1, "positive": int(np.sum(x > 0))})

    ref = monte_carlo_simulation(plain, trials=2500, seed=4, chunk=1000, keep_samples=True)
    for workers in (1, 2):
        got = monte_carlo_simulation(counted, trials=2500, seed=4, chunk=1000, keep_samples=True, workers=workers)
        np.testing.assert_array_equal(got.samples, ref.samples)
        assert got.counts["chunks"] == 3
        # the positive draws of the three whole chunks, recomputed from the same streams
        from avcmm_drake.metrology.uncertainty.streams import chunk_stream, root_seed_sequence

        root = root_seed_sequence(4)
        assert got.counts["positive"] == sum(int(np.sum(plain(chunk_stream(root, c), 1000) > 0)) for c in range(3))
    assert ref.counts is None


def test_an_executor_of_other_processes_gets_the_simulation_pickled_once_per_run(monkeypatch):
    # an executor that, like a process pool or Dask, pickles every task's arguments: the run's
    # simulate (a closure over its data) is serialised once, each "worker" unpickles it once per
    # run, and the values are those of the serial run bit for bit
    import pickle
    from concurrent.futures import Executor, Future

    from avcmm_drake.metrology.uncertainty import core

    data = np.linspace(1.0, 2.0, 5)

    def simulate(rng, m):
        return rng.normal(0.0, 1.0, (m, 5)) @ data

    class PicklingExecutor(Executor):
        tasks = 0

        def submit(self, fn, *args):
            PicklingExecutor.tasks += 1
            fn, args = pickle.loads(pickle.dumps((fn, args)))  # what crosses to another process
            f = Future()
            f.set_result(fn(*args))
            return f

    shipped = []
    real = core._Shipped.__init__
    monkeypatch.setattr(core._Shipped, "__init__", lambda self, s: shipped.append(self) or real(self, s))
    monkeypatch.setattr(core, "_SHIPPED", {})
    loads = []
    real_loads = pickle.loads
    monkeypatch.setattr(pickle, "loads", lambda b: loads.append(bytes(b)) or real_loads(b))
    ref = monte_carlo_simulation(simulate, trials=5000, seed=3, chunk=1000, keep_samples=True)
    got = monte_carlo_simulation(simulate, trials=5000, seed=3, chunk=1000, keep_samples=True,
                                 executor=PicklingExecutor())
    np.testing.assert_array_equal(got.samples, ref.samples)
    assert PicklingExecutor.tasks == 4  # the first chunk runs here, the other four as tasks
    assert len(shipped) == 1  # pickled once for the run
    # each task's envelope is unpickled (4), the simulation's own bytes once (cached by the run's token)
    assert sum(b == shipped[0].payload for b in loads) == 1 and len(loads) == 5
    assert list(core._SHIPPED) == [shipped[0].token]
