"""What a sweep worker keeps between runs (wam_mic._reuse): a run gives the same numbers, bit
for bit, with or without it, and nothing is kept for inputs that differ."""

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from wam_mic import _reuse
from wam_mic.errors import InputError
from wam_mic.experiments import run
from wam_mic.experiments.scenario import load_scenario
from wam_mic.learning.gmm import GaussianMixture
from wam_mic.learning.hyperparameters import GMMInit
from wam_mic.sweeps import worker
from wam_mic.sweeps.executor import demonstration_bundle
from wam_mic.sweeps.spec import iter_variants, load_sweep
from wam_mic.sweeps.worker import Task

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

TIMING = ("wall_time_s", "real_time_factor")


@pytest.fixture(autouse=True)
def nothing_kept():
    _reuse.disable()
    yield
    _reuse.disable()


def test_off_computes_every_time_on_once_per_key():
    calls = []

    def make(value):
        def compute():
            calls.append(value)
            return [value]

        return compute

    assert _reuse.reuse("k", 1, make(1)) is not _reuse.reuse("k", 1, make(1))
    assert len(calls) == 2 and _reuse.hits("k") == 0
    _reuse.enable()
    first = _reuse.reuse("k", 1, make(1))
    assert _reuse.reuse("k", 1, make(1)) is first and _reuse.hits("k") == 1
    assert _reuse.reuse("k", 2, make(2)) == [2]  # another key: computed
    assert _reuse.reuse("other", 1, make(3)) == [3]  # another kind: its own keys
    assert _reuse.reuse("k", None, make(4)) is not _reuse.reuse("k", None, make(4))  # unkeyed
    assert calls == [1, 1, 1, 2, 3, 4, 4]


def test_only_the_most_recent_keys_are_kept_and_exceptions_never():
    _reuse.enable()
    for key in range(3):
        _reuse.reuse("k", key, lambda key=key: key, keep=2)
    assert _reuse.reuse("k", 0, lambda: "again", keep=2) == "again"  # 0 was dropped
    assert _reuse.reuse("k", 2, lambda: "again", keep=2) == 2

    def fails():
        raise ValueError("no")

    for _ in range(2):  # raised each time: not kept
        with pytest.raises(ValueError, match="no"):
            _reuse.reuse("k", "bad", fails)


def test_digest_reads_values_dtype_and_shape():
    a = np.arange(6.0).reshape(2, 3)
    assert _reuse.digest(a) == _reuse.digest(a.copy()) == _reuse.digest(np.asfortranarray(a))
    assert _reuse.digest(a) != _reuse.digest(a.reshape(3, 2))
    assert _reuse.digest(a) != _reuse.digest(a.astype(np.float32))
    b = a.copy()
    b[1, 2] = np.nextafter(b[1, 2], np.inf)  # one ulp
    assert _reuse.digest(a) != _reuse.digest(b)


def _data(seed=0):
    rng = np.random.default_rng(seed)
    return np.vstack([rng.normal(0.0, 1.0, (60, 2)), rng.normal(4.0, 0.5, (60, 2))])


def test_gmm_fit_is_kept_for_equal_inputs_only():
    X = _data()
    fresh = GaussianMixture.fit(X, 2, seed=3)
    _reuse.enable()
    kept = GaussianMixture.fit(X, 2, seed=3)
    assert GaussianMixture.fit(X.copy(), 2, seed=3) is kept  # the same values: the same fit
    for name in ("weights", "means", "covariances"):  # what reuse keeps is what a fit gives
        np.testing.assert_array_equal(getattr(kept, name), getattr(fresh, name))
        assert not getattr(kept, name).flags.writeable
    changed = X.copy()
    changed[0, 0] += 1e-9
    others = [
        GaussianMixture.fit(changed, 2, seed=3),
        GaussianMixture.fit(X, 3, seed=3),
        GaussianMixture.fit(X, 2, seed=4),
        GaussianMixture.fit(X, 2, seed=3, reg_covar=1e-5),
        GaussianMixture.fit(X, 2, init=GMMInit.TIME_BASED, lengths=[60, 60]),
    ]
    assert all(other is not kept for other in others)
    hits = _reuse.hits("gmm")
    GaussianMixture.fit(X, 2, seed=np.random.default_rng(3))  # a generator: never kept
    GaussianMixture.fit(X, 2, seed=np.random.default_rng(3))
    assert _reuse.hits("gmm") == hits
    for _ in range(2):  # bad data raises each time: nothing kept for it
        with pytest.raises(InputError, match="n_components"):
            GaussianMixture.fit(X[:1], 2, seed=3)


def _leaves(value, path="log"):
    """Every array (and number) of a TickLog or a command, by attribute path."""
    if dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):
            yield from _leaves(getattr(value, f.name), f"{path}.{f.name}")
    elif isinstance(value, tuple | list):
        for i, item in enumerate(value):
            yield from _leaves(item, f"{path}.{i}")
    else:
        yield path, value


def assert_same_run(a, b):
    """Two runs' logs and summaries equal bit for bit (but the wall time)."""
    left, right = dict(_leaves(a.log)), dict(_leaves(b.log))
    assert left.keys() == right.keys()
    for path, value in left.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, right[path], err_msg=path)  # NaN == NaN
        else:
            assert value == right[path], path
    summary = {k: v for k, v in a.summary.items() if k not in TIMING}
    assert summary == {k: v for k, v in b.summary.items() if k not in TIMING}


def _short(name, **changes):
    scenario = load_scenario(name)
    return dataclasses.replace(scenario, duration=0.8, **changes)


def test_a_wam_run_is_bit_identical_with_what_another_variant_left():
    """The perturbation scenario (pulses and their counterfactuals, forked MjData) with the
    GMM baseline: run alone, then after a variant of other ``lambda_R`` and push in a
    process that keeps the scene and the GMM's EM, then again."""
    base = load_scenario("perturbation")
    pulse = dataclasses.replace(base.perturbations[0], start=0.2, duration=0.05)
    alone = _short("perturbation", perturbations=(pulse,))
    gmm = dataclasses.replace(alone, policy=dataclasses.replace(alone.policy, kind="gmm"))
    other = dataclasses.replace(
        gmm,
        policy=dataclasses.replace(gmm.policy, lambda_R=0.05),
        perturbations=(dataclasses.replace(pulse, force=(0.0, -30.0, 0.0)),),
    )
    fresh = run(gmm)
    _reuse.enable()
    first = run(other)
    assert _reuse.hits("scene") == 0
    kept = run(gmm)
    assert kept.scene is first.scene and _reuse.hits("scene") == 1
    assert _reuse.hits("gmm") >= 1  # the same demonstrations: EM ran once for both
    assert_same_run(fresh, kept)
    assert_same_run(fresh, run(gmm))  # a run leaves what is kept as it found it


def test_a_sweep_task_gives_the_same_summary_with_and_without_reuse(tmp_path: Path):
    """Through the worker (which turns reuse on), three variants of the unit-mass transport:
    each one's summary, run in a process that ran the others first, equals its own alone."""
    repo = Path(__file__).resolve().parents[1]
    table = tomllib.loads((repo / "scenarios" / "transport.toml").read_text())
    table["duration"] = 0.5
    table["demonstrations"]["files"] = [f"bundled:{f}" for f in table["demonstrations"]["files"]]
    (tmp_path / "base.toml").write_text(tomli_w.dumps(table))
    (tmp_path / "sweep.toml").write_text(
        'base = "base.toml"\n[[axis]]\nkey = "policy.lambda_R"\nvalues = [0.05, 0.1, 0.2]\n'
    )
    variants = list(iter_variants(load_sweep(tmp_path / "sweep.toml"), tmp_path / "runs"))
    bundle, entries = demonstration_bundle(variants)
    tasks = [Task(v.hash, v.scenario.name, v.toml, entries[v.hash]) for v in variants]
    alone = []
    for task in tasks:
        _reuse.disable()
        alone.append(worker.run_task(task, bundle))
    _reuse.disable()
    together = [worker.run_task(task, bundle) for task in tasks]
    assert _reuse.enabled() and _reuse.hits("scene") == 2 and _reuse.hits("gmm") == 2
    for a, b in zip(alone, together, strict=True):
        assert a.status == b.status == "ok"
        # (but where the worker put its copies of the demonstrations)
        skip = (*TIMING, "parameters", "demonstrations")
        assert {k: v for k, v in a.summary.items() if k not in skip} == {
            k: v for k, v in b.summary.items() if k not in skip
        }
