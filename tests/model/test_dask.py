"""Fitting on a Dask distributed cluster: a real LocalCluster of two worker processes gives the model the
local worker processes give, bit for bit; an unreachable scheduler is a clear error."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from costmap_learning.config import FitConfig, load_config
from costmap_learning.demonstrations.csv_loader import load_demonstrations
from costmap_learning.demonstrations.generator import generate_demonstrations, large_generator_config
from costmap_learning.demonstrations.records import Demonstrations
from costmap_learning.errors import ConfigError, SchedulerError
from costmap_learning.model import cluster
from costmap_learning.model.fitting import fit_model

distributed = pytest.importorskip("distributed", reason="Dask distributed is not installed")


@pytest.fixture(scope="module")
def local_cluster() -> Iterator[str]:
    """A LocalCluster of 2 worker processes with one thread each; yields the scheduler's address."""
    with distributed.LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None, host="127.0.0.1"
    ) as lc:
        yield str(lc.scheduler_address)


@pytest.fixture(scope="module")
def four_groups(tmp_path_factory: pytest.TempPathFactory) -> Demonstrations:
    path = tmp_path_factory.mktemp("dask") / "g4.csv"
    generate_demonstrations(large_generator_config(4, seed=5)).write_csv(path)
    demos, _ = load_demonstrations(path)
    return demos


@pytest.mark.parametrize("method", ["thesis", "regularised", "place_settings"])
def test_dask_model_equals_the_multiprocessing_one(
    local_cluster: str, four_groups: Demonstrations, method: str
) -> None:
    config = FitConfig(n_jobs=2, method=method)
    seen: list[tuple[int, int]] = []
    on_cluster = fit_model(
        four_groups, config, scheduler=local_cluster, progress=lambda key, done, total: seen.append((done, total))
    )
    local = fit_model(four_groups, config)
    assert len(local.groups) == len(four_groups.group_keys()) >= 4
    assert list(on_cluster.groups) == list(local.groups)
    assert on_cluster.same_as(local)
    assert seen == [(i, len(local.groups)) for i in range(len(local.groups) + 1)]


def test_results_come_back_in_job_order_with_a_small_window(
    local_cluster: str, four_groups: Demonstrations, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(cluster, "_JOBS_PER_THREAD", 1)  # window of 8 < jobs: submitted as results come in
    out = list(cluster.fit_on_cluster(local_cluster, abs, range(-20, 0)))
    assert out == list(range(20, 0, -1))


def test_unreachable_scheduler_is_a_clear_error(four_groups: Demonstrations, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(SchedulerError, match=r"cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'.*dask scheduler"):
        fit_model(four_groups, FitConfig(), scheduler="tcp://127.0.0.1:9")


def test_a_failing_job_is_reported_with_its_cause(local_cluster: str) -> None:
    with pytest.raises(SchedulerError, match=r"a group fit failed on the Dask cluster.*ZeroDivisionError"):
        list(cluster.fit_on_cluster(local_cluster, _divide, [1, 0]))


def _divide(x: int) -> float:
    return 1 / x


def test_the_config_names_the_scheduler(local_cluster: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config_file = tmp_path / "c.toml"
    config_file.write_text(f'[fit]\nscheduler = "{local_cluster}"\n', encoding="utf-8")
    config = load_config(config_file)
    assert config.fit.scheduler == local_cluster
    assert config.fit == FitConfig() and config.fit.fingerprint() == FitConfig().fingerprint()  # not in the cache key
    used: list[str] = []
    real = cluster.fit_on_cluster
    monkeypatch.setattr(cluster, "fit_on_cluster", lambda address, *a: used.append(address) or real(address, *a))
    demos, _ = load_demonstrations(None)
    fit_model(demos, config.fit)
    assert used == [local_cluster]
    with pytest.raises(ConfigError, match=r"\[fit\]\.scheduler: expected str"):
        config_file.write_text("[fit]\nscheduler = 8786\n", encoding="utf-8")
        load_config(config_file)


def test_a_cluster_without_workers_fails_the_fit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cluster, "NO_WORKERS_TIMEOUT_S", 2.0)
    with distributed.LocalCluster(n_workers=0, dashboard_address=None, host="127.0.0.1") as empty:
        with pytest.raises(SchedulerError, match=r"has had no worker for 2 s; start workers with `dask worker"):
            list(cluster.fit_on_cluster(str(empty.scheduler_address), abs, [-1]))
