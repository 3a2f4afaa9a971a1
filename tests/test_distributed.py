"""A sweep on a real Dask cluster (scheduler and worker processes over TCP on loopback) gives the
same table as the local run."""

import json

import pyarrow.parquet as pq

from pamarm.cli import main

import dask.distributed as distributed  # noqa: E402  (a test dependency: a missing one must fail, not skip)

from test_sweep import same_table  # noqa: E402


def test_sweep_on_a_local_tcp_cluster_equals_the_local_run(tmp_path, capsys):
    args = ["sweep", "--duration", "0.5", "--sample", "task.load=4:12", "--sample", "brake.coil_time_constant=0.005:0.04",
            "--n", "16", "--seed", "5", "--param", "controller.law=none,energy", "--chunk-size", "4", "--quiet", "--json"]
    local = tmp_path / "local"
    assert main([*args, "--out", str(local), "--workers", "2"]) == 0
    capsys.readouterr()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        with distributed.Client(address) as client:
            workers = client.scheduler_info()["workers"]
            assert len(workers) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in workers)
        remote = tmp_path / "remote"
        assert main([*args, "--out", str(remote), "--scheduler", address]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["executor"] == "dask" and report["computed_cases"] == 32
    assert report["workers"] >= 1  # the worker processes that ran chunks
    assert report["steady_runs_per_s"] > 0.0  # 8 chunks on the cluster's 2 workers: 6 of them timed
    a, b = pq.read_table(local / "sweep.parquet"), pq.read_table(remote / "sweep.parquet")
    assert a.num_rows == 32 and set(a.column("status").to_pylist()) == {"ok"}
    assert same_table(a, b)
