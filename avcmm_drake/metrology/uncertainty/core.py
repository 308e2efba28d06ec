"""Generic Monte Carlo propagation of distributions (JCGM 101:2008, thesis 4.6).

:func:`monte_carlo` propagates the distributions of N input quantities through
any vectorised model ``y = f(X)`` of one or k output quantities, either with a
fixed number of trials M ("a priori" mode, JCGM 101 7.2) or with the adaptive
procedure of JCGM 101 7.9 as the thesis implements it (section 4.6, Fig 4.13,
Appendix B ``amcSim``; :mod:`~avcmm_drake.metrology.uncertainty.adaptive`).
This module holds the entry points, the result, the chunked evaluation of the
model and the a-priori mode.

Random numbers come from :mod:`avcmm_drake.metrology.uncertainty.streams`: one
stream per chunk of ``chunk`` trials, the model always evaluated on whole
chunks, so a given seed gives bit-identical values whatever M, the batch size
or the number of worker threads.  At most ``chunk - 1`` trials beyond the last
used one are evaluated and discarded.
"""
from __future__ import annotations

import numbers
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..progress import Cancelled, ProgressCallback, ProgressInfo, notify
from .statistics import (
    adaptive_batch_size,
    check_count,
    check_n_dig,
    check_probability,
    coverage_interval,
    minimum_trials,
)
from .streams import DEFAULT_CHUNK, chunk_stream, root_seed_sequence

__all__ = ["DEFAULT_MAX_TRIALS", "MonteCarloResult", "ChunkValues", "monte_carlo", "monte_carlo_simulation"]

DEFAULT_MAX_TRIALS = 1_000_000
#: Largest |model value| accepted: squares of larger values summed over 1e9 trials could
#: overflow float64 (1.8e308), giving u = inf; no quantity in SI units comes near it.
MAX_VALUE = 1e100
"""Default cap on the trials of an adaptive run (the thesis's ``amcSim`` used 300 000)."""

Model = Callable[[np.ndarray], np.ndarray]
Sampler = Callable[[np.random.Generator, int], np.ndarray]


def _frozen(a):
    if isinstance(a, np.ndarray):
        a.setflags(write=False)
    return a


@dataclass(frozen=True)
class MonteCarloResult:
    """Result of :func:`monte_carlo`.  Values are in the model's output unit.

    For a model returning shape (m,) the values are floats; for shape (m, k)
    they are arrays of shape (k,) and ``covariance``/``correlation`` are (k, k).

    Attributes
    ----------
    y : float or ndarray
        Estimate of the output quantity: mean of the model values (JCGM 101 7.6).
    u : float or ndarray
        Standard uncertainty u(y): standard deviation of the model values, M - 1
        in the denominator (JCGM 101 7.6).
    interval : (low, high)
        Probabilistically symmetric 100p % coverage interval (JCGM 101 7.7.2).
    shortest_interval : (low, high)
        Shortest 100p % coverage interval (JCGM 101 7.7.3).
    p : float
        Coverage probability.
    trials : int
        Number of model values used for the results.
    stable : bool
        Adaptive mode: the stopping rule of JCGM 101 7.9.4 was met.  A priori
        mode (no statistical test is made there): all requested trials ran.
        Always ``False`` for a cancelled run.
    mode : str
        ``"a priori"`` or ``"adaptive"``.
    cancelled : bool
        The progress callback stopped the run; the results use the trials done.
    capped : bool
        Adaptive mode stopped by ``max_trials`` before stabilising.
    n_dig : int or None
        Significant digits of the adaptive mode.
    spread : str or None
        Stopping statistic of the adaptive mode, ``"average"`` or ``"values"``.
    batch_size : int or None
        Trials per batch M of the adaptive mode.
    batches : int
        Complete batches h (adaptive); 0 in the a priori mode.
    tolerance : float or ndarray or None
        Numerical tolerance delta from the final u(y) (adaptive mode).
    batch_spread : dict or None
        Adaptive mode: ``{"y", "u", "low", "high"}`` -> 2 s_a after the last
        batch (see ``spread``).
    covariance, correlation : ndarray (k, k) or None
        Covariance (unit**2) and correlation of the k measurands; ``None`` for a
        model with 1-D output.  A measurand with zero variance has correlation 0
        with the others.
    samples : ndarray or None
        The model values, (trials,) or (trials, k), if ``keep_samples`` was set.
    seed_entropy : int or tuple of int
        Entropy of the root SeedSequence: pass it as ``seed`` (with
        ``seed_spawn_key`` empty) to repeat the run.
    seed_spawn_key : tuple of int
        Spawn key of the root SeedSequence (empty for an int seed).
    chunk : int
        Trials per random stream.
    max_trials : int or None
        Cap of the adaptive mode.
    counts : dict or None
        Sums over the evaluated chunks of the counts a ``simulate`` returned with its
        values (:class:`ChunkValues`, e.g. trials a fallback handled); ``None`` if it
        returned none.  The same serial or on an executor.
    """

    y: float | np.ndarray
    u: float | np.ndarray
    interval: tuple
    shortest_interval: tuple
    p: float
    trials: int
    stable: bool
    mode: str
    cancelled: bool = False
    capped: bool = False
    n_dig: int | None = None
    spread: str | None = None
    batch_size: int | None = None
    batches: int = 0
    tolerance: float | np.ndarray | None = None
    batch_spread: dict | None = None
    covariance: np.ndarray | None = None
    correlation: np.ndarray | None = None
    samples: np.ndarray | None = None
    seed_entropy: int | tuple = 0
    seed_spawn_key: tuple = ()
    chunk: int = DEFAULT_CHUNK
    max_trials: int | None = None
    counts: dict | None = None

    @property
    def measurands(self) -> int | None:
        """Number k of output quantities, ``None`` for a model with 1-D output."""
        return None if self.covariance is None else int(self.covariance.shape[0])

    def to_dict(self, **kwargs) -> dict:
        """JSON-ready dict; see :func:`avcmm_drake.metrology.uncertainty.report.result_to_dict`."""
        from .report import result_to_dict

        return result_to_dict(self, **kwargs)

    def to_json(self, path, **kwargs):
        """Write :meth:`to_dict` to ``path`` (see ``report.write_json``)."""
        from .report import write_json

        return write_json(path, self, **kwargs)


@dataclass(frozen=True)
class ChunkValues:
    """What a ``simulate(rng, m)`` may return instead of its values: the (m,) or (m, k) values
    and integer ``counts`` of that chunk (name -> int), summed over the evaluated chunks into
    :attr:`MonteCarloResult.counts`.  Picklable, so the counts come back from an executor's
    workers with the values."""

    values: np.ndarray
    counts: dict


class _ModelOnInputs:
    """``model(sampler(rng, m))`` with the shape checks of the sampler's inputs."""

    name = "model"

    def __init__(self, model, sampler):
        self.model = model
        self.sampler = sampler
        self.n_inputs: int | None = None  # fixed by the first chunk (always run serially)

    def __call__(self, rng, size: int, c: int):
        x = np.asarray(self.sampler(rng, size), dtype=float)
        if x.ndim != 2 or x.shape[0] != size:
            raise ValueError(
                f"sampler returned shape {x.shape} for {size} trials; expected ({size}, N), "
                "one row of N input values per trial"
            )
        if self.n_inputs is None:
            self.n_inputs = x.shape[1]
        elif x.shape[1] != self.n_inputs:
            raise ValueError(
                f"sampler returned {x.shape[1]} inputs per trial in chunk {c}; "
                f"expected {self.n_inputs} as in the first chunk"
            )
        return self.model(x), x


class _Simulation:
    """A user ``simulate(rng, m)`` that returns the model values directly."""

    name = "simulate"

    def __init__(self, simulate):
        self.simulate = simulate

    def __call__(self, rng, size: int, c: int):
        return self.simulate(rng, size), None


def _draw_chunk(simulate, root, size: int, c: int):
    """Model values of chunk ``c`` from its own stream: the unit of work sent to an executor.

    A plain function of picklable arguments, so a process pool or a Dask cluster can run it.
    """
    return simulate(chunk_stream(root, c), size, c)


#: Simulations unpickled in this (worker) process, by the run's token; the last few runs only.
_SHIPPED: dict = {}
_SHIPPED_KEEP = 4


class _Shipped:
    """A run's ``simulate`` serialised once, for an executor in other processes.

    An executor pickles every task's arguments: a simulation that carries its error model and
    contacts (a closure, so cloudpickle walks it) cost 12.7 ms per task to pickle (FN503 ring,
    full error model, measured), more than a batched chunk's work.  This holds the bytes, pickled
    once; each worker process unpickles them once per run (cached by ``token``) and reuses the
    object for every chunk of the run.  The values are the same: the same function on the same
    streams.
    """

    def __init__(self, simulate):
        import uuid

        try:
            import cloudpickle as dumper  # closures and local functions (what Dask uses)
        except ImportError:  # pragma: no cover - dask brings cloudpickle
            import pickle as dumper
        self.name = simulate.name
        self.token = uuid.uuid4().hex
        self.payload = dumper.dumps(simulate)

    def __call__(self, rng, size: int, c: int):
        fn = _SHIPPED.get(self.token)
        if fn is None:
            import pickle

            fn = _SHIPPED[self.token] = pickle.loads(self.payload)
            while len(_SHIPPED) > _SHIPPED_KEEP:
                _SHIPPED.pop(next(iter(_SHIPPED)))
        return fn(rng, size, c)


class _ChunkEvaluator:
    """Draws and evaluates whole chunks, checks shapes, hands out trial ranges."""

    def __init__(self, simulate, root, chunk, executor):
        self.simulate = simulate
        self.root = root
        self.chunk = chunk
        self.executor = executor
        self._shipped = None  # simulate pickled once for an executor of other processes
        self.n_outputs: int | None = None  # None: 1-D output; fixed by the first chunk
        self._known = False
        self._cache: tuple[int, np.ndarray] | None = None  # last, partly used chunk
        self.counts: dict[int, dict] = {}  # chunk -> the counts its simulate returned (ChunkValues)

    def total_counts(self) -> dict | None:
        """The counts of the evaluated chunks, summed by name (None if no chunk returned any)."""
        if not self.counts:
            return None
        total: dict = {}
        for counts in self.counts.values():
            for name, value in counts.items():
                total[name] = total.get(name, 0) + int(value)
        return total

    def _remote(self):
        """What the executor's tasks call: ``simulate`` itself in threads, else pickled once (:class:`_Shipped`)."""
        if isinstance(self.executor, ThreadPoolExecutor):
            return self.simulate
        if self._shipped is None:
            self._shipped = _Shipped(self.simulate)
        return self._shipped

    def _evaluate(self, c: int) -> np.ndarray:
        return self._check(c, *_draw_chunk(self.simulate, self.root, self.chunk, c))

    def _check(self, c: int, raw, x) -> np.ndarray:
        size = self.chunk
        name = self.simulate.name
        if isinstance(raw, ChunkValues):
            self.counts[c] = dict(raw.counts)
            raw = raw.values
        given = f"inputs of shape {x.shape}" if x is not None else f"m={size} trials"
        # A copy: the values are kept across chunks, whatever buffer the model reuses.
        y = np.array(raw, dtype=float)
        if y.ndim not in (1, 2) or y.shape[0] != size:
            raise ValueError(
                f"{name} returned shape {y.shape} for {given}; expected "
                f"({size},) or ({size}, k), one row of output values per trial"
            )
        k = None if y.ndim == 1 else y.shape[1]
        if not self._known:
            self.n_outputs, self._known = k, True
        elif k != self.n_outputs:
            want = "(m,)" if self.n_outputs is None else f"(m, {self.n_outputs})"
            raise ValueError(
                f"{name} returned shape {y.shape} in chunk {c}; expected {want} as in the "
                "first chunk"
            )
        finite = np.isfinite(y) if y.ndim == 1 else np.all(np.isfinite(y), axis=1)
        if not np.all(finite):
            row = int(np.argmin(finite))
            inputs = "" if x is None else f" (inputs {x[row].tolist()})"
            raise ValueError(
                f"{name} returned {y[row].tolist()} for trial {c * size + row}{inputs}; "
                "every trial must give finite output values"
            )
        small = np.abs(y) <= MAX_VALUE if y.ndim == 1 else np.all(np.abs(y) <= MAX_VALUE, axis=1)
        if not np.all(small):
            row = int(np.argmin(small))
            inputs = "" if x is None else f" (inputs {x[row].tolist()})"
            raise ValueError(
                f"{name} returned {y[row].tolist()} for trial {c * size + row}{inputs}; values above "
                f"{MAX_VALUE:g} in magnitude overflow the variance (check the model's units)"
            )
        return y if y.ndim == 2 else y[:, None]

    def values(self, start: int, n: int, on_chunk) -> tuple[np.ndarray, bool]:
        """Values of trials start .. start+n-1 as (n, k); (values so far, True) if cancelled."""
        size = self.chunk
        parts: list[np.ndarray] = []
        done = 0

        def take(c, y2):
            nonlocal done
            lo = max(start, c * size) - c * size
            hi = min(start + n, (c + 1) * size) - c * size
            parts.append(y2[lo:hi])
            done += hi - lo
            if hi < size:
                self._cache = (c, y2)
            on_chunk(start + done)

        todo = list(range(start // size, (start + n - 1) // size + 1))
        try:
            if self._cache is not None and self._cache[0] == todo[0]:
                take(todo.pop(0), self._cache[1])
            if todo and not self._known:
                # The first chunk fixes N and k; later ones (maybe in threads) are checked.
                c = todo.pop(0)
                take(c, self._evaluate(c))
            if self.executor is None or len(todo) < 2:
                for c in todo:
                    take(c, self._evaluate(c))
            else:
                futures = [self.executor.submit(_draw_chunk, self._remote(), self.root, size, c) for c in todo]
                try:
                    for c, f in zip(todo, futures, strict=True):
                        take(c, self._check(c, *f.result()))
                finally:
                    for f in futures:
                        f.cancel()
        except Cancelled:
            return _stack(parts, self.n_outputs), True
        return _stack(parts, self.n_outputs), False


def _stack(parts, k):
    if not parts:
        return np.empty((0, 1 if k is None else k))
    return np.concatenate(parts, axis=0)


def _squeeze(a, vector: bool):
    if vector:
        return _frozen(np.array(a, dtype=float))
    return float(np.asarray(a).reshape(-1)[0])


def _finish(values: np.ndarray, vector: bool, p: float, keep_samples: bool, **fields):
    """Results from all values (n, k)."""
    y = values.mean(axis=0)
    u = values.std(axis=0, ddof=1)
    low, high = coverage_interval(values, p, "symmetric")
    slow, shigh = coverage_interval(values, p, "shortest")
    covariance = correlation = None
    if vector:
        covariance = np.atleast_2d(np.cov(values, rowvar=False, ddof=1))
        scale = np.where(u > 0, u, 1.0)
        correlation = covariance / np.outer(scale, scale)
        zero = u == 0
        correlation[zero, :] = 0.0
        correlation[:, zero] = 0.0
        np.fill_diagonal(correlation, 1.0)
    samples = None
    if keep_samples:
        samples = values if vector else values[:, 0]
        samples = _frozen(np.array(samples))
    return MonteCarloResult(
        y=_squeeze(y, vector),
        u=_squeeze(u, vector),
        interval=(_squeeze(low, vector), _squeeze(high, vector)),
        shortest_interval=(_squeeze(slow, vector), _squeeze(shigh, vector)),
        p=p,
        trials=int(values.shape[0]),
        covariance=_frozen(covariance),
        correlation=_frozen(correlation),
        samples=samples,
        **fields,
    )


def monte_carlo(
    model: Model,
    sampler: Sampler,
    *,
    p: float = 0.95,
    trials: int | None = None,
    n_dig: int | None = None,
    max_trials: int = DEFAULT_MAX_TRIALS,
    seed=None,
    chunk: int = DEFAULT_CHUNK,
    progress: ProgressCallback | None = None,
    keep_samples: bool = False,
    adaptive_interval: str = "symmetric",
    spread: str = "average",
    workers: int = 1,
    executor=None,
) -> MonteCarloResult:
    """Monte Carlo evaluation of y, u(y) and coverage intervals of ``y = model(x)``.

    Give exactly one of ``trials`` (a priori mode, fixed M) or ``n_dig``
    (adaptive mode, JCGM 101 7.9 / thesis 4.6; see the module docstring).

    Parameters
    ----------
    model : callable
        ``model(x)`` maps inputs of shape (m, N) to outputs (m,) (one measurand)
        or (m, k) (k measurands), vectorised over the m trials.  Must return
        finite values.
    sampler : callable
        ``sampler(rng, m)`` draws m trials of the N input quantities from the
        numpy Generator ``rng`` and returns shape (m, N).  It is always called
        with ``m = chunk``; draw in a fixed order so the numbers depend only on
        the stream.
    p : float
        Coverage probability of the intervals, 0 < p < 1.
    trials : int, optional
        Number of trials M (a priori mode); at least ``minimum_trials(p)``
        (11 for p = 0.95).  JCGM 101 7.2.2 asks for M large compared with
        1/(1 - p), e.g. 10**4 times larger; that is the user's choice here.
    n_dig : int, optional
        Significant decimal digits of u(y) that must be stable (adaptive mode), >= 1.
    max_trials : int
        Adaptive mode: cap on the total trials; at least two batches.  The run
        never exceeds it: it stops before a batch that would.
    seed : None, int, sequence of int or numpy.random.SeedSequence
        Root of the random streams (see :mod:`~avcmm_drake.metrology.uncertainty.streams`).  ``None`` draws
        fresh entropy, reported in ``seed_entropy``.
    chunk : int
        Trials per random stream and per model call (>= 1).  Results for a seed
        depend on ``chunk`` but on nothing else.
    progress : callable, optional
        ``progress(trials_done, trials_planned, info)`` after every chunk;
        ``trials_planned`` is None in the adaptive mode.  Return ``False`` or
        raise :class:`~avcmm_drake.metrology.progress.Cancelled` to stop: the
        result then has ``cancelled=True``, ``stable=False`` and uses the trials
        done.
    keep_samples : bool
        Keep the model values in ``samples``.
    adaptive_interval : {"symmetric", "shortest"}
        Coverage interval whose endpoints must stabilise in the adaptive mode.
    spread : {"average", "values"}
        Adaptive stopping statistic s_a: ``"average"`` is the standard deviation
        of the average of the h batch values, eq 4.49 and JCGM 101 7.9.4 e;
        ``"values"`` the standard deviation of the batch values themselves, as
        the thesis's MATLAB ``amcSim`` computes it (``std(y)``), sqrt(h) times
        stricter.  That statistic estimates the scatter of one batch and does
        not shrink as batches accumulate, so it stops only if one batch of M
        trials already meets the tolerance (or by chance); otherwise the cap
        ends the run.
    workers : int
        Threads evaluating chunks concurrently (>= 1); the numbers do not depend
        on it.  Useful when the model releases the GIL (numpy on large chunks).
    executor : concurrent.futures.Executor, optional
        Evaluate the chunks there instead (e.g. a Dask cluster's executor from
        :func:`avcmm_drake.distributed.open_executor`; then the model must be
        picklable).  Each chunk is one task with its own stream, so the numbers
        are the same bit for bit whatever the executor and its number of workers.

    Returns
    -------
    MonteCarloResult

    Raises
    ------
    ValueError
        For an argument out of range, both or neither of ``trials``/``n_dig``, a
        sampler or model output of the wrong shape, or a non-finite model value.
    Cancelled
        If the run is cancelled before ``minimum_trials(p)`` trials were done,
        too few for any result.

    Examples
    --------
    >>> def sampler(rng, m):
    ...     return rng.normal(0.0, 1.0, size=(m, 4))
    >>> r = monte_carlo(lambda x: x.sum(axis=1), sampler, trials=100_000, seed=1)
    >>> round(r.u, 1), r.trials, r.stable
    (2.0, 100000, True)
    >>> a = monte_carlo(lambda x: x.sum(axis=1), sampler, n_dig=1, seed=1)
    >>> a.mode, a.stable, a.trials, a.batches
    ('adaptive', True, 20000, 2)
    """
    if not callable(model):
        raise TypeError(f"model={model!r} must be callable: model(x (m, N)) -> (m,) or (m, k)")
    if not callable(sampler):
        raise TypeError(f"sampler={sampler!r} must be callable: sampler(rng, m) -> (m, N)")
    return _run(
        _ModelOnInputs(model, sampler),
        p=p,
        trials=trials,
        n_dig=n_dig,
        max_trials=max_trials,
        seed=seed,
        chunk=chunk,
        progress=progress,
        keep_samples=keep_samples,
        adaptive_interval=adaptive_interval,
        spread=spread,
        workers=workers,
        executor=executor,
    )


def monte_carlo_simulation(
    simulate: Callable[[np.random.Generator, int], np.ndarray],
    *,
    p: float = 0.95,
    trials: int | None = None,
    n_dig: int | None = None,
    max_trials: int = DEFAULT_MAX_TRIALS,
    seed=None,
    chunk: int = DEFAULT_CHUNK,
    progress: ProgressCallback | None = None,
    keep_samples: bool = False,
    adaptive_interval: str = "symmetric",
    spread: str = "average",
    workers: int = 1,
    executor=None,
) -> MonteCarloResult:
    """:func:`monte_carlo` for a simulation that draws and evaluates in one step.

    For models whose random inputs are not a plain (m, N) array, e.g. the CMM
    reuse method: draw the error realizations of m trials from ``rng``, add
    them to the recorded contacts and fit the features.

    Parameters
    ----------
    simulate : callable
        ``simulate(rng, m)`` returns the model values of m trials, shape (m,) or
        (m, k), drawing every random number from the Generator ``rng`` (always
        called with ``m = chunk``, once per chunk), or a :class:`ChunkValues` of
        them with counts to sum into the result's ``counts``.
    p, trials, n_dig, max_trials, seed, chunk, progress
        As for :func:`monte_carlo`.
    keep_samples, adaptive_interval, spread, workers, executor
        As for :func:`monte_carlo`.

    Returns
    -------
    MonteCarloResult

    Raises
    ------
    ValueError, Cancelled
        As for :func:`monte_carlo`.

    Examples
    --------
    >>> r = monte_carlo_simulation(lambda rng, m: rng.normal(5.0, 0.1, m), trials=10_000, seed=3)
    >>> round(r.y, 2), round(r.u, 2)
    (5.0, 0.1)
    """
    if not callable(simulate):
        raise TypeError(
            f"simulate={simulate!r} must be callable: simulate(rng, m) -> (m,) or (m, k)"
        )
    return _run(
        _Simulation(simulate),
        p=p,
        trials=trials,
        n_dig=n_dig,
        max_trials=max_trials,
        seed=seed,
        chunk=chunk,
        progress=progress,
        keep_samples=keep_samples,
        adaptive_interval=adaptive_interval,
        spread=spread,
        workers=workers,
        executor=executor,
    )


def _run(
    simulate,
    *,
    p,
    trials,
    n_dig,
    max_trials,
    seed,
    chunk,
    progress,
    keep_samples,
    adaptive_interval,
    spread,
    workers,
    executor=None,
) -> MonteCarloResult:
    p = check_probability(p)
    if (trials is None) == (n_dig is None):
        raise ValueError(
            "give exactly one of trials= (a priori mode) or n_dig= (adaptive mode); "
            f"got trials={trials!r}, n_dig={n_dig!r}"
        )
    chunk = check_count("chunk", chunk, 1)
    workers = check_count("workers", workers, 1)
    if spread not in ("average", "values"):
        raise ValueError(f"spread={spread!r} must be 'average' (eq 4.49) or 'values' (amcSim)")
    if adaptive_interval not in ("symmetric", "shortest"):
        raise ValueError(
            f"adaptive_interval={adaptive_interval!r} must be 'symmetric' or 'shortest'"
        )
    m_min = minimum_trials(p)
    if trials is not None:
        trials = check_count("trials", trials, 1)
        if trials < m_min:
            raise ValueError(
                f"trials={trials} is too few for a {100 * p:g} % coverage interval; "
                f"need at least {m_min}"
            )
    else:
        n_dig = check_n_dig(n_dig)
        batch = adaptive_batch_size(p)
        max_trials = check_count("max_trials", max_trials, 1)
        if max_trials < 2 * batch:
            raise ValueError(
                f"max_trials={max_trials} must allow at least two batches of M={batch} trials "
                f"(>= {2 * batch}) for p={p:g}"
            )
    root = root_seed_sequence(seed)
    entropy = root.entropy
    common = dict(
        seed_entropy=int(entropy)
        if isinstance(entropy, numbers.Integral)
        else tuple(int(v) for v in entropy),
        seed_spawn_key=tuple(int(v) for v in root.spawn_key),
        chunk=chunk,
    )
    if executor is not None and workers != 1:
        raise ValueError(f"give workers={workers} threads or an executor, not both")
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise TypeError(f"executor={executor!r} has no submit(fn, *args); expected a concurrent.futures.Executor")
    own = ThreadPoolExecutor(max_workers=workers) if workers > 1 else None
    executor = own if executor is None else executor
    try:
        evaluator = _ChunkEvaluator(simulate, root, chunk, executor)
        if trials is not None:
            return _with_counts(_a_priori(evaluator, trials, p, progress, keep_samples, m_min, common), evaluator)
        from .adaptive import run_adaptive  # here: adaptive builds on this module's helpers

        return _with_counts(run_adaptive(
            evaluator,
            n_dig,
            batch,
            max_trials,
            p,
            progress,
            keep_samples,
            adaptive_interval,
            spread,
            m_min,
            common,
        ), evaluator)
    finally:
        if own is not None:
            own.shutdown(wait=True, cancel_futures=True)


def _with_counts(result: MonteCarloResult, evaluator: _ChunkEvaluator) -> MonteCarloResult:
    import dataclasses

    counts = evaluator.total_counts()
    return result if counts is None else dataclasses.replace(result, counts=counts)


def _a_priori(evaluator, trials, p, progress, keep_samples, m_min, common):
    info = ProgressInfo(mode="a priori")
    values, cancelled = evaluator.values(
        0, trials, lambda done: notify(progress, done, trials, info)
    )
    _check_enough(values.shape[0], m_min, cancelled)
    return _finish(
        values,
        evaluator.n_outputs is not None,
        p,
        keep_samples,
        stable=not cancelled,
        mode="a priori",
        cancelled=cancelled,
        **common,
    )


def _check_enough(n: int, m_min: int, cancelled: bool) -> None:
    if cancelled and n < m_min:
        raise Cancelled(
            f"Monte Carlo run cancelled after {n} trials, fewer than the {m_min} needed "
            "for a coverage interval: no result"
        )
