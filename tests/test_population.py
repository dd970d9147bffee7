"""Populations in chunks (simwire.population, simwire.store): in process and on an
in-process Dask LocalCluster of 2 workers, equal to the single-process batch run."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from simwire.compiler import Batch, compile as compile_model
from simwire.diagram import load_diagram
from simwire.population import Bundle, PopulationJob, run_population, split_batch
from simwire.sweep import parse_sweeps

from conftest import simwire_cli, write_diagram

distributed = pytest.importorskip("distributed")
pytest.importorskip("zarr")

SHORT = {"time.stop": 0.2}  # motor_pid for 0.2 s, every 10th of 2000 steps recorded
EVERY = 10


def reference(batch, overrides=SHORT, diagram="motor_pid", **run):
    """The single-process batch run of the same members."""
    model = compile_model(load_diagram(diagram, overrides=overrides), batch=batch)
    return model.run(record_every=EVERY, **run)


def assert_traces_equal(result, ref, members=None):
    for name in ref.names:
        got = np.asarray(result.signal(name))
        if members is not None:
            got = got[:, members]
        np.testing.assert_allclose(got, ref.signal(name), rtol=1e-12, atol=1e-12, err_msg=name)


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, processes=False, threads_per_worker=1,
                                       dashboard_address=None)
    with distributed.Client(cluster) as dask_client:
        yield dask_client
    cluster.close()


# ----------------------------------------------------------------------------- chunks
def test_split_batch_covers_every_member_once():
    batch = parse_sweeps(["pid.kp=linspace(1, 20, 10)", "pid.kd=[0.1, 0.2]"])
    for chunk in (1, 3, 7, 20, 64):
        parts = split_batch(batch, chunk)
        assert [m0 for m0, _ in parts] == list(range(0, batch.size, chunk))
        assert sum(p.size for _, p in parts) == batch.size
        for key, values in batch.values.items():
            assert [v for _, p in parts for v in p.values[key]] == values
        assert [lab for _, p in parts for lab in p.labels] == batch.labels
    with pytest.raises(ValueError):
        split_batch(batch, 0)


def test_in_process_chunks_equal_one_batch(tmp_path):
    batch = parse_sweeps(["pid.kp=linspace(1, 20, 7)"])
    job = PopulationJob.create("motor_pid", SHORT, bundle=False, record_every=EVERY)
    population = run_population(job, batch, chunk=3, store=tmp_path / "results.zarr", progress=False)
    assert population.completed and population.meta["population"]["chunks"] == 3
    assert_traces_equal(population.result(), reference(batch))


# ----------------------------------------------------------------------------- on Dask
def test_distributed_sweep_equals_local_and_the_store_reads_back(client, tmp_path):
    batch = parse_sweeps(["pid.kp=linspace(1, 20, 7)", "pid.kd=[0.3, 0.5]"])  # 14 members
    job = PopulationJob.create("motor_pid", SHORT, record_every=EVERY)
    seen = []
    population = run_population(job, batch, client=client, chunk=4, store=tmp_path / "results.zarr",
                                progress=lambda done, failed, total: seen.append((done, failed, total)))
    ref = reference(batch)
    assert population.completed, population.meta["reason"]
    assert [s[0] for s in seen][-1] == 14 and len(seen) == 4 and all(s[2] == 14 for s in seen)
    meta = population.meta["population"]
    assert meta["chunks"] == 4 and meta["chunks_done"] == 4 and meta["workers"] == 2
    result = population.result()  # from the store, lazily
    from simwire.store import MemberMajor
    assert isinstance(result.signals["rec.angle"], MemberMajor)
    assert result.signal("rec.angle").shape == ref.signal("rec.angle").shape
    assert_traces_equal(result, ref)
    np.testing.assert_array_equal(result.signals["rec.angle"][:, 5], ref.signal("rec.angle")[:, 5])
    np.testing.assert_array_equal(result.signals["rec.angle"].members(2, 4),
                                  ref.signal("rec.angle")[:, 2:4].transpose(1, 0, 2))
    np.testing.assert_array_equal(result.time, ref.time)
    assert result.batch_values["pid.kp"] == pytest.approx(ref.batch_values["pid.kp"])
    assert result.meta["status"] == "completed" and len(result.meta["chunks_done"]) == 4

    xr = pytest.importorskip("xarray")
    ds = xr.open_zarr(tmp_path / "results.zarr")
    assert ds["rec.angle"].dims[:2] == ("member", "time")
    assert ds.sizes["member"] == 14 and ds.sizes["time"] == len(ref.time)
    assert "pid.kp" in ds.coords and "pid.kd" in ds.coords and "failed" in ds.coords
    np.testing.assert_allclose(ds["pid.kp"].values, ref.batch_values["pid.kp"])
    np.testing.assert_allclose(ds["rec.angle"].values[:, :, 0], ref["rec.angle"].T, rtol=1e-12)
    assert ds.attrs["status"] == "completed"


def test_distributed_seeded_monte_carlo_equals_local(client):
    from simwire.montecarlo import monte_carlo_batch
    diagram = load_diagram("motor_pid", overrides=SHORT)
    batch = monte_carlo_batch(["pid.kp=normal(1, 0.1)x9", "motor.Jm=uniform(0.8, 1.2)x9"], diagram, seed=7)
    job = PopulationJob.create("motor_pid", SHORT, record_every=EVERY)
    population = run_population(job, batch, client=client, chunk=3, progress=False)  # in memory
    assert population.completed and population.meta["population"]["chunks"] == 3
    assert population.store is None
    assert_traces_equal(population.result(), reference(batch))


def test_statistics_of_chunks_merged_equal_the_whole(client):
    from simwire.stats import StatisticsSpec
    batch = parse_sweeps(["pid.kp=linspace(2, 20, 10)"])
    spec = StatisticsSpec(quantiles=(5, 50, 95))
    job = PopulationJob.create("motor_pid", SHORT, record_every=EVERY, statistics=spec)
    population = run_population(job, batch, client=client, chunk=3, progress=False)
    assert population.completed
    merged = population.statistics
    whole = reference(batch, statistics=spec).statistics
    got, want = merged.table(), whole.table()
    for key in ("count", "mean", "std", "min", "max"):
        np.testing.assert_allclose(got[key], want[key], rtol=1e-12, atol=1e-12, err_msg=key)
    for key in ("p5", "p50", "p95"):  # merged quantiles: within the summary's accuracy
        assert np.all((got[key] >= want["min"] - 1e-12) & (got[key] <= want["max"] + 1e-12))
    a, b = merged.members_summary(), whole.members_summary()
    np.testing.assert_array_equal(a["member"], np.arange(10))
    for key in ("final", "max_abs", "rms"):
        np.testing.assert_allclose(a[key], b[key], rtol=1e-12, err_msg=key)


def test_interrupt_after_the_first_chunk_leaves_a_readable_store(client, tmp_path):
    batch = parse_sweeps(["pid.kp=linspace(1, 20, 12)"])
    job = PopulationJob.create("motor_pid", SHORT, record_every=EVERY)

    def ctrl_c(done, failed, total):
        raise KeyboardInterrupt

    population = run_population(job, batch, client=client, chunk=2, store=tmp_path / "results.zarr",
                                progress=ctrl_c)
    assert population.status == "interrupted"
    from simwire.results import Result
    stored = Result.read(tmp_path)  # no meta.json: the store itself
    assert stored.meta["status"] == "interrupted"
    chunks = stored.meta["chunks_done"]
    assert len(chunks) == 1 and chunks[0][1] == 2
    m0 = chunks[0][0]
    members = list(range(m0, m0 + 2))
    ref = reference(Batch(size=2, values={k: v[m0:m0 + 2] for k, v in batch.values.items()}))
    assert_traces_equal(stored, ref, members)
    done = np.asarray(stored.store["done"][...])
    assert done.sum() == 2 and done[members].all()
    others = np.asarray(stored.signal("rec.angle"))[:, ~done]
    assert np.isnan(others).all()


def test_interrupt_in_process_keeps_the_finished_chunks(tmp_path):
    batch = parse_sweeps(["pid.kp=linspace(1, 20, 6)"])
    job = PopulationJob.create("motor_pid", SHORT, bundle=False, record_every=EVERY)
    calls = []

    def ctrl_c(done, failed, total):
        calls.append(done)
        if len(calls) == 2:
            raise KeyboardInterrupt

    population = run_population(job, batch, chunk=2, store=tmp_path / "results.zarr", progress=ctrl_c)
    assert population.status == "interrupted" and population.meta["population"]["members_done"] == 4
    from simwire.store import read_result
    stored = read_result(tmp_path)
    assert stored.meta["status"] == "interrupted" and stored.meta["chunks_done"] == [[0, 2], [2, 2]]
    assert_traces_equal(stored, reference(Batch(size=4, values={"pid.kp": batch.values["pid.kp"][:4]})),
                        list(range(4)))


def test_the_store_keeps_vector_parameters_and_statistics_arrays(tmp_path):
    from simwire.store import PopulationStore, read_result, statistics_arrays
    times = np.linspace(0, 1, 5)
    store = PopulationStore(tmp_path / "results.zarr", 4, times, [("rec.v", 2, "V")], 3,
                            {"plant.p": [[1.0, 2.0]] * 4, "pid.kp": ["1/2", 1, 2, 3]}, {"diagram": "d"})
    data = np.arange(5 * 3 * 2, dtype=float).reshape(5, 3, 2)
    store.write_chunk(0, 3, {"rec.v": data}, statistics={"mean": np.ones((5, 2)), "attrs": np.array('{"a": 1}')})
    back = read_result(tmp_path)
    assert back.meta["status"] == "running" and back.meta["members_done"] == 3
    np.testing.assert_array_equal(np.asarray(back.signal("rec.v"))[:, :3], data)
    assert np.isnan(back.signal("rec.v")[:, 3]).all()
    assert back.batch_values["pid.kp"] == [0.5, 1.0, 2.0, 3.0]  # expressions evaluated
    arrays = statistics_arrays(back.store)
    assert arrays["attrs"] == '{"a": 1}' and arrays["mean"].shape == (5, 2)
    xr = pytest.importorskip("xarray")
    ds = xr.open_zarr(tmp_path / "results.zarr")
    assert ds["plant.p"].dims == ("member", "plant.p.k") and ds["rec.v"].attrs["unit"] == "V"


# ----------------------------------------------------------------------------- failures
def test_an_unstable_member_fails_alone_and_is_reported(client, tmp_path):
    gains = [5.0, -1e7, 12.0, 20.0, 8.0]  # kp = -1e7: positive feedback, overflows at ~0.4 s
    batch = parse_sweeps([f"pid.kp={gains}"])
    overrides = {"time.stop": 0.5}
    job = PopulationJob.create("motor_pid", overrides, record_every=EVERY)
    population = run_population(job, batch, client=client, chunk=2, store=tmp_path / "results.zarr",
                                progress=False)
    assert population.completed
    assert [f["member"] for f in population.failures] == [1]
    failure = population.failures[0]
    assert failure["parameters"] == {"pid.kp": -1e7}
    assert failure["time"] is not None and 0 < failure["time"] <= 0.5
    assert failure["block"] and failure["reason"]
    assert population.meta["population"]["members_failed"] == 1
    assert population.meta["failures"][0]["member"] == 1
    stable = [0, 2, 3, 4]
    ref = reference(Batch(size=4, values={"pid.kp": [gains[i] for i in stable]}), overrides)
    result = population.result()
    assert_traces_equal(result, ref, stable)
    angle = np.asarray(result.signal("rec.angle"))[:, 1, 0]
    after = result.time >= failure["time"]
    assert np.isnan(angle[after]).all() and np.isfinite(angle[~after]).all()
    assert result.meta["failures"][0]["member"] == 1
    assert bool(np.asarray(result.store["failed"][...])[1])
    assert "member 1 (pid.kp=-1e+07) failed" in population.summary()


def test_fail_fast_stops_the_population(tmp_path):
    batch = parse_sweeps(["pid.kp=[5, 6, -1e7, 12]"])
    job = PopulationJob.create("motor_pid", {"time.stop": 0.5}, bundle=False, record_every=EVERY,
                               failures="stop")
    population = run_population(job, batch, chunk=2, store=tmp_path / "results.zarr", progress=False)
    assert population.status == "failed" and "non-finite" in population.meta["reason"]
    from simwire.store import read_result
    stored = read_result(tmp_path)
    assert stored.meta["status"] == "failed" and stored.meta["chunks_done"] == [[0, 2]]


# ----------------------------------------------------------------------------- bundles
def test_a_bundled_diagram_runs_on_a_worker_after_its_files_moved(client, tmp_path):
    folder = tmp_path / "model"
    (folder / "data").mkdir(parents=True)
    t = np.linspace(0, 1, 11)
    (folder / "data" / "wave.csv").write_text("time,u\n" + "".join(f"{a:g},{np.sin(3 * a):.17g}\n" for a in t))
    spec = {"name": "table_gain", "time": {"stop": 1, "step": 0.01},
            "blocks": {"src": {"type": "source.table", "file": "data/wave.csv", "columns": ["u"]},
                       "g": {"type": "math.gain", "k": 2.0},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["src.u -> g.in", "g.out -> rec.y"]}
    path = write_diagram(folder, spec)
    batch = parse_sweeps(["g.k=[1, 2, 3, 4, 5]"])
    ref = compile_model(load_diagram(path), batch=batch).run(record_every=EVERY)
    job = PopulationJob.create(str(path), record_every=EVERY)
    assert sorted(job.bundle.files) == ["d.yaml", "data/wave.csv"] and job.bundle.main == "d.yaml"
    assert Bundle.create(str(path)).digest == job.bundle.digest  # the content decides
    shutil.move(str(folder), str(tmp_path / "moved"))  # the original files are gone
    population = run_population(job, batch, client=client, chunk=2, progress=False)
    assert population.completed, population.meta["reason"]
    assert_traces_equal(population.result(), ref)
    copy = job.bundle.materialize()
    assert (copy.parent / "data" / "wave.csv").is_file() and copy.name == "d.yaml"


def test_bundle_holds_sub_diagrams_their_data_and_data_values(client, tmp_path):
    import textwrap
    folder = tmp_path / "model"
    (folder / "lib").mkdir(parents=True)
    (folder / "lib" / "table.csv").write_text("time,x\n0,1\n1,3\n")
    (folder / "start.csv").write_text("v\n0.5\n0.7\n")
    (folder / "lib" / "source.yaml").write_text(textwrap.dedent("""\
        blocks:
          tab: {type: source.table, file: table.csv, columns: [x]}
          amp: {type: math.gain, k: 1}
        connect:
          - tab.x -> amp.in
        outputs:
          y: amp.out
        """))
    (folder / "outer.yaml").write_text(textwrap.dedent("""\
        time: {stop: 1, step: 0.1}
        parameters:
          k0: {data: start.csv, column: v, row: 2}
        blocks:
          src: {type: diagram, file: lib/source.yaml}
          g: {type: math.gain, k: k0}
          rec: {type: sink.recorder}
        connect:
          - src.y -> g.in
          - g.out -> rec.y
        """))
    bundle = Bundle.create(str(folder / "outer.yaml"))
    assert sorted(bundle.files) == ["lib/source.yaml", "lib/table.csv", "outer.yaml", "start.csv"]
    batch = parse_sweeps(["src/amp.k=[1, 2, 3]"])
    ref = compile_model(load_diagram(folder / "outer.yaml"), batch=batch).run(record_every=EVERY)
    job = PopulationJob(str(folder / "outer.yaml"), bundle, record_every=EVERY)
    shutil.rmtree(folder)
    population = run_population(job, batch, client=client, chunk=2, progress=False)
    assert population.completed, population.meta["reason"]
    assert_traces_equal(population.result(), ref)


def test_bundle_carries_fmus():
    from simwire.diagram import find_diagram
    fmu = find_diagram("motor_pid_fmu").parent.parent / "fmus" / "build" / "motor.fmu"
    if not fmu.is_file():
        pytest.skip("fmus/build/motor.fmu not built (make fmus)")
    bundle = Bundle.create("motor_pid_fmu")
    assert sorted(bundle.files) == ["diagrams/motor_pid_fmu.yaml", "fmus/build/motor.fmu"]
    assert bundle.files["fmus/build/motor.fmu"] == fmu.read_bytes()


# ----------------------------------------------------------------------------- the CLI
@pytest.mark.slow
def test_cli_distributed_sweep_writes_a_store(tmp_path):
    out = tmp_path / "o"
    done = simwire_cli("run", "motor_pid", "--sweep", "pid.kp=[5, 10, 15]", "--set", "time.stop=0.2",
                       "--every", "10", "--workers", "2", "--chunk", "2", "-o", out)
    assert done.returncode == 0, done.stderr
    assert (out / "results.zarr").is_dir() and (out / "meta.json").is_file()
    assert "3 of 3 members done, 0 failed" in done.stdout and "results.zarr" in done.stdout
    from simwire.results import Result
    result = Result.read(out)
    assert_traces_equal(result, reference(parse_sweeps(["pid.kp=[5, 10, 15]"])))


def test_cli_in_process_population_options(tmp_path):
    from simwire.cli import main
    from simwire.results import Result
    out = tmp_path / "o"
    code = main(["run", "motor_pid", "--sweep", "pid.kp=[5, -1e7, 15]", "--set", "time.stop=0.5",
                 "--every", "10", "--chunk", "2", "-q", "-o", str(out)])
    assert code == 0
    assert not (out / "results.zarr").exists() and (out / "results.npz").is_file()
    result = Result.read(out)
    assert [f["member"] for f in result.meta["failures"]] == [1]
    ref = reference(parse_sweeps(["pid.kp=[5, 15]"]), {"time.stop": 0.5})
    assert_traces_equal(result, ref, [0, 2])


def test_cli_statistics_only(tmp_path, capsys):
    from simwire.cli import main
    from simwire.montecarlo import monte_carlo_batch
    from simwire.stats import PopulationStatistics
    out = tmp_path / "o"
    code = main(["run", "motor_pid", "--monte-carlo", "pid.kp=normal(1, 0.1)x6", "--seed", "3", "--set",
                 "time.stop=0.2", "--every", "10", "--statistics", "10,90", "--chunk", "2", "-q", "-o", str(out)])
    printed = capsys.readouterr().out
    assert code == 0 and (out / "statistics.npz").is_file() and not (out / "results.npz").exists()
    with np.load(out / "statistics.npz") as arrays:
        stats = PopulationStatistics.from_arrays(dict(arrays))
    # the same members in one batch with their traces kept: numpy's statistics of those
    overrides = {"time.stop": 0.2}
    batch = monte_carlo_batch(["pid.kp=normal(1, 0.1)x6"], load_diagram("motor_pid", overrides=overrides), seed=3)
    angle = reference(batch, overrides).signal("rec.angle")[:, :, 0]
    table = stats.signal("rec.angle")
    np.testing.assert_allclose(table["mean"][:, 0], angle.mean(axis=1), rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(table["max"][:, 0], angle.max(axis=1))
    # three chunks merged: quantiles within the documented rank bound of the exact ones
    bound = stats.quantile_rank_bound()[:, 0]
    for q in (10, 90):
        low = [np.quantile(row, max(q / 100 - e, 0)) for row, e in zip(angle, bound)]
        high = [np.quantile(row, min(q / 100 + e, 1)) for row, e in zip(angle, bound)]
        got = table[f"p{q}"][:, 0]
        assert np.all((np.asarray(low) - 1e-12 <= got) & (got <= np.asarray(high) + 1e-12))
    # the Monte Carlo table: max |angle| over the run per member, its median across members
    row = next(line for line in printed.splitlines() if line.startswith("| rec.angle[0] |"))
    assert float(row.split("|")[4]) == pytest.approx(np.median(np.abs(angle).max(axis=0)), rel=1e-3)


@pytest.mark.parametrize("args, words", [
    (["--workers", "0"], "--workers"),
    (["--workers", "2"], "needs a population"),
    (["--chunk", "-3", "--sweep", "pid.kp=[1, 2]"], "--chunk"),
    (["--statistics", "5,200", "--sweep", "pid.kp=[1, 2]"], "percentages"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1", "--sweep", "pid.kp=[1, 2]"], "not allowed"),
])
def test_cli_bad_population_options_exit_2(args, words, capsys, tmp_path):
    from simwire.cli import main
    try:
        code = main(["run", "motor_pid", "-o", str(tmp_path / "o"), *args])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and words in err and "Traceback" not in err


# ----------------------------------------------------------------------------- FMUs
def test_an_fmu_travels_in_the_bundle_and_is_unpacked_once_per_worker_process(client, tmp_path, private_tmp,
                                                                              monkeypatch):
    from fmu_fixtures import FMUFactory
    from simwire.fmus import _fmi_archive
    fmus = FMUFactory(tmp_path / "fmus")
    folder = tmp_path / "model"
    folder.mkdir()
    (folder / "lag.fmu").write_bytes(Path(fmus.lag(2)).read_bytes())
    spec = {"name": "fmu_pop", "time": {"stop": 1.0, "step": 0.01},
            "blocks": {"u": {"type": "source.constant", "value": 1.0},
                       "lag": {"type": "fmu", "path": "lag.fmu"}, "rec": {"type": "sink.recorder"}},
            "connect": ["u.out -> lag.u", "lag.y -> rec.y"]}
    path = write_diagram(folder, spec)
    batch = parse_sweeps(["u.value=[1, 2, 3, 4, 5, 6]"])
    job = PopulationJob.create(str(path), record_every=EVERY)
    assert "lag.fmu" in job.bundle.files
    unpacked = []
    real = _fmi_archive.extract
    monkeypatch.setattr(_fmi_archive, "extract", lambda archive: unpacked.append(archive.path) or real(archive))
    population = run_population(job, batch, client=client, chunk=1, progress=False)
    # the in-process cluster's two workers share this process: one unpacking for six chunks
    assert population.status == "completed" and len(unpacked) == 1
    y = population.result().signal("rec.y")[:, :, 0]
    t = population.result().time
    for b, u in enumerate([1, 2, 3, 4, 5, 6]):  # the lag FMU: y' = u - y, y(0) = 0
        np.testing.assert_allclose(y[:, b], u * (1 - np.exp(-t)), rtol=0, atol=1e-9)


def test_statistics_of_many_chunks_merge_as_they_arrive_and_equal_the_whole(tmp_path):
    # 12 members in 6 chunks: 4 merged into one as they arrive (MERGE_FAN), then a last
    # merge of that and the 2 others -- depth 2, never more than 4 parts held at once
    from simwire.population import MERGE_FAN
    from simwire.stats import StatisticsSpec
    assert MERGE_FAN == 4
    batch = parse_sweeps(["pid.kp=linspace(5, 16, 12)"])
    spec = StatisticsSpec(quantiles=(10.0, 50.0, 90.0))
    job = PopulationJob.create("motor_pid", SHORT, bundle=False, record_every=EVERY, statistics=spec)
    stats = run_population(job, batch, chunk=2, progress=False).statistics
    angle = reference(batch).signal("rec.angle")[:, :, 0]
    table = stats.signal("rec.angle")
    assert stats.depth == 2 and stats.members == 12
    np.testing.assert_allclose(table["mean"][:, 0], angle.mean(axis=1), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(table["std"][:, 0], angle.std(axis=1), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(table["min"][:, 0], angle.min(axis=1))
    np.testing.assert_array_equal(table["max"][:, 0], angle.max(axis=1))
    bound = stats.quantile_rank_bound()[:, 0]
    for q in (10, 50, 90):
        low = np.array([np.quantile(row, max(q / 100 - e, 0)) for row, e in zip(angle, bound)])
        high = np.array([np.quantile(row, min(q / 100 + e, 1)) for row, e in zip(angle, bound)])
        got = table[f"p{q}"][:, 0]
        assert np.all((low - 1e-12 <= got) & (got <= high + 1e-12))
