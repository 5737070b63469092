"""``modal-harness import``: CSV and UFF 58 files -> MCAP v1, and its errors (issue 6, item 3)."""

from __future__ import annotations

import numpy as np
import pytest

import harness
import scenes
from harness.cli import main
from harness.data.lab_import import frf_to_zoh_pulse

FORCE = [0.5, -1.0, 2.0, 0.25, -0.75, 1.5]
ACC = [[0.1, 0.2], [0.3, -0.1], [0.0, 0.5], [0.2, 0.2], [-0.4, 0.1], [0.6, -0.3]]


def _write_csv(path, t=None, force=FORCE, acc=ACC, header='"Force","Acc1","Acc2","Fs",'):
    lines = [header]
    for k, (f, (a1, a2)) in enumerate(zip(force, acc, strict=True)):
        extra = "400" if k == 0 else ""
        row = f"{f},{a1},{a2},{extra},"
        lines.append(row if t is None else f"{t[k]},{row}")
    path.write_text("\n".join(lines) + "\n\n")  # trailing blank line, as in the F-16 file
    return path


def _csv_args(src, out, *more):
    return ["import", "csv", str(src), "--inputs", "Force", "--outputs", "Acc1,Acc2",
            "--quantity", "acceleration", "--collocated", "Force=Acc1", "--out", str(out), *more]


def test_csv_round_trip_with_units_and_scales(tmp_path):
    src = _write_csv(tmp_path / "lab.csv")
    out = tmp_path / "x.mcap"
    assert main(_csv_args(src, out, "--fs", "400", "--input-units", "kN", "--output-units",
                          "g", "--output-scale", "2,1")) == 0
    exp = harness.read_experiment(out)
    assert exp.dt == 1 / 400
    assert exp.output_quantity == "acceleration"
    assert exp.collocated == {"Force": "Acc1"}
    assert exp.tests[0].excitation == "arbitrary"
    np.testing.assert_allclose(exp.tests[0].u[:, 0], np.array(FORCE) * 1e3)
    np.testing.assert_allclose(exp.tests[0].y, np.array(ACC) * [2 * 9.80665, 9.80665])
    np.testing.assert_allclose(exp.tests[0].t, np.arange(6) / 400)


def test_csv_time_column_and_indices(tmp_path):
    t = [0.0, 0.01, 0.02, 0.03, 0.04, 0.05]
    src = _write_csv(tmp_path / "lab.csv", t=t, header="time,Force,Acc1,Acc2,Fs,")
    out = tmp_path / "x.mcap"
    args = ["import", "csv", str(src), "--inputs", "1", "--outputs", "2,3", "--quantity",
            "velocity", "--time", "time", "--units", "N,mm/s", "--out", str(out)]
    assert main(args) == 0
    exp = harness.read_experiment(out)
    assert exp.dt == pytest.approx(0.01)
    np.testing.assert_allclose(exp.tests[0].y, np.array(ACC) * 1e-3)


@pytest.mark.parametrize(("change", "extra", "message"), [
    ("missing", ["--fs", "400", "--units", "N,SI"], "no column 'Acc9'"),
    ("nonuniform", ["--time", "time", "--units", "N,SI"], "not uniform"),
    ("units", ["--fs", "400", "--units", "N,furlongs"], "unknown acceleration output unit"),
    ("nounits", ["--fs", "400"], "--input-units"),
    ("nodt", ["--units", "N,SI"], "--dt SECONDS"),
    ("nan", ["--fs", "400", "--units", "N,SI"], "data row 3, column 'Acc2'"),
    ("text", ["--fs", "400", "--units", "N,SI"], "is not a number"),
    ("collocated", ["--fs", "400", "--units", "N,SI", "--collocated", "Acc1=Force"],
     "must be an input"),
])
def test_bad_input_is_a_clear_error_and_writes_nothing(tmp_path, capsys, change, extra, message):
    acc = [list(r) for r in ACC]
    t = None
    header = '"Force","Acc1","Acc2","Fs",'
    outputs = "Acc1,Acc2"
    if change == "missing":
        outputs = "Acc1,Acc9"
    if change == "nonuniform":
        t = [0.0, 0.01, 0.02, 0.031, 0.04, 0.05]
        header = "time," + header
    if change == "nan":
        acc[2][1] = "nan"
    if change == "text":
        acc[4][0] = "oops"
    src = _write_csv(tmp_path / "lab.csv", t=t, acc=acc, header=header)
    out = tmp_path / "x.mcap"
    args = _csv_args(src, out, *extra)
    args[args.index("Acc1,Acc2")] = outputs
    if change == "collocated":
        args.remove("Force=Acc1")
        args.remove("--collocated")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert list(tmp_path.iterdir()) == [src]  # nothing (not even a temporary file) written


_BASE = {"inputs": ("Force",), "outputs": ("Acc1", "Acc2"), "quantity": "acceleration",
         "input_units": "N", "output_units": "SI", "collocated": {"Force": "Acc1"},
         "fs": 400.0}


@pytest.mark.parametrize(("change", "fields", "flag"), [
    ({"fs": None}, ("dt", "fs", "time_column"), "--fs HZ"),
    ({"dt": 0.01}, ("dt", "fs", "time_column"), "--dt SECONDS"),
    ({"quantity": "strain"}, ("quantity",), "--quantity"),
    ({"output_scale": (1.0, 2.0, 3.0)}, ("output_scale",), "--output-scale"),
    ({"input_scale": (0.0,)}, ("input_scale",), "--input-scale"),
    ({"collocated": {"Acc1": "Force"}}, ("collocated",), "--collocated IN=OUT"),
    ({"inputs": ()}, ("inputs", "outputs"), "--inputs"),
])
def test_library_errors_name_fields_and_the_cli_adds_the_flag(tmp_path, change, fields, flag):
    """The library names the ImportOptions field, never a flag; the CLI's message adds it."""
    from harness.cli.import_data import flag_error
    from harness.data.lab_import import (
        ImportOptionError,
        ImportOptions,
        experiment_from_table,
        read_csv,
    )

    table = read_csv(_write_csv(tmp_path / "lab.csv"))
    with pytest.raises(ImportOptionError) as info:
        experiment_from_table(table, ImportOptions(**{**_BASE, **change}))
    assert info.value.fields == fields
    assert "--" not in str(info.value)
    assert all(f in str(info.value) for f in fields)
    said = str(flag_error(info.value))
    assert said.startswith(str(info.value)) and flag in said


def test_compressed_csv_is_read_as_its_text(tmp_path):
    import gzip
    import lzma

    from harness.data.lab_import import read_csv

    plain = read_csv(_write_csv(tmp_path / "lab.csv"))
    text = (tmp_path / "lab.csv").read_bytes()
    for suffix, compress in ((".xz", lzma.compress), (".gz", gzip.compress)):
        path = tmp_path / f"lab.csv{suffix}"
        path.write_bytes(compress(text))
        table = read_csv(path)
        assert table.names == plain.names
        for name in plain.names:
            np.testing.assert_array_equal(table.columns[name], plain.columns[name])


def test_f16_file_header_is_read(tmp_path):
    # the F-16 CSV: quoted names, a trailing comma on every line, Fs in the first row only
    from harness.data.lab_import import read_csv

    table = read_csv(_write_csv(tmp_path / "f16like.csv"))
    assert table.names == ("Force", "Acc1", "Acc2", "Fs")
    assert table.columns["Force"].size == 6
    assert np.isnan(table.columns["Fs"][1:]).all()


def _uff_time(path, records, dt):
    import pyuff

    f = pyuff.UFF(str(path))
    for node, direction, data in records:
        f.write_sets(pyuff.prepare_58(
            func_type=1, rsp_node=node, rsp_dir=direction, ref_node=1, ref_dir=3,
            data=np.asarray(data, dtype=float), x=np.arange(len(data)) * dt,
            id1=f"time {node}", abscissa_spacing=1, abscissa_spec_data_type=17,
            ordinate_spec_data_type=12, orddenom_spec_data_type=13), mode="add")
    return path


def test_uff_time_records(tmp_path):
    src = _uff_time(tmp_path / "t.uff", [(1, 3, FORCE), (2, 3, [a for a, _ in ACC]),
                                          (3, -3, [b for _, b in ACC])], dt=0.005)
    out = tmp_path / "t.mcap"
    args = ["import", "uff", str(src), "--inputs", "1+Z", "--outputs", "2+Z,3-Z", "--quantity",
            "acceleration", "--units", "N,m/s^2", "--collocated", "1+Z=2+Z", "--out", str(out)]
    assert main(args) == 0
    exp = harness.read_experiment(out)
    assert exp.dt == pytest.approx(0.005)
    assert exp.outputs == ("2+Z", "3-Z")
    np.testing.assert_allclose(exp.tests[0].y, ACC)


def test_uff_time_without_frf_records_says_so(tmp_path, capsys):
    src = _uff_time(tmp_path / "t.uff", [(1, 3, FORCE)], dt=0.005)
    args = ["import", "uff", str(src), "--frf", "--quantity", "acceleration", "--units", "N,SI",
            "--out", str(tmp_path / "x.mcap")]
    assert main(args) == 2
    assert "no FRF record" in capsys.readouterr().err


def _receptance(scene, f_hz):
    """Continuous displacement FRF (L, p, m) of a scene at f_hz."""
    M, D, K = scene.M, scene.D, scene.K
    out = []
    for f in f_hz:
        w = 2 * np.pi * f
        out.append(scene.H @ np.linalg.solve(K - w * w * M + 1j * w * D, scene.B))
    return np.array(out)


def test_uff_frf_records_give_the_pulse_test_modes(tmp_path):
    import pyuff

    import identification as idn

    scene = scenes.load("spring_mass_3dof")
    df, f_max = 0.01, 5.0  # 100 s record: the modes have decayed; Nyquist 5 Hz (dt 0.1 s)
    f = np.arange(0, f_max + df / 2, df)
    H = _receptance(scene, f)
    src = tmp_path / "frf.uff"
    uf = pyuff.UFF(str(src))
    for j, ref in enumerate(scene.input_names):
        for i, rsp in enumerate(scene.output_names):
            uf.write_sets(pyuff.prepare_58(
                func_type=4, rsp_node=int(rsp[1:]), rsp_dir=1, ref_node=int(ref[1:]), ref_dir=1,
                data=H[:, i, j], x=f, id1=f"{rsp}/{ref}", abscissa_spacing=1,
                abscissa_spec_data_type=18, ordinate_spec_data_type=8,
                orddenom_spec_data_type=13), mode="add")
    out = tmp_path / "frf.mcap"
    col_in = "2+X"  # f2 drives q2
    args = ["import", "uff", str(src), "--frf", "--quantity", "displacement", "--units", "N,m",
            "--collocated", f"{col_in}=2+X", "--out", str(out)]
    assert main(args) == 0
    exp = harness.read_experiment(out)
    assert exp.dt == pytest.approx(0.1)
    assert all(t.excitation == "pulse" for t in exp.tests)
    markov = np.stack([t.y for t in exp.tests], axis=2)
    exact = scene.markov(dt=0.1, n=markov.shape[0])
    # the ZOH pulse response up to aliasing of the FRF above 5 Hz (receptance: ~ 1/f^2)
    assert np.max(np.abs(markov[1:400] - exact[1:400])) < 5e-3 * np.abs(exact).max()
    got = idn.complex_modes_discrete(idn.era(markov[:400], dt=0.1, order=6))
    ref = idn.complex_modes_discrete(idn.era(exact[:400], dt=0.1, order=6))
    np.testing.assert_allclose(got.natural_frequency, ref.natural_frequency, rtol=1e-3)


def test_frf_to_zoh_pulse_matches_exact_markov():
    scene = scenes.load("spring_mass_3dof")
    f = np.arange(0, 5.0 + 0.005, 0.01)
    fm = frf_to_zoh_pulse(f, _receptance(scene, f), dt=0.1)
    exact = scene.markov(dt=0.1, n=200)
    assert np.max(np.abs(fm.markov[1:200] - exact[1:200])) < 5e-3 * np.abs(exact).max()


def test_uff_frf_import_feeds_the_harness_pipeline(tmp_path):
    import pyuff

    from harness.pipeline.identify import identify

    scene = scenes.load("spring_mass_3dof")
    f = np.arange(0, 5.0 + 0.005, 0.01)
    H = _receptance(scene, f)
    src = tmp_path / "frf.uff"
    uf = pyuff.UFF(str(src))
    for i, rsp in enumerate(scene.output_names):
        uf.write_sets(pyuff.prepare_58(
            func_type=4, rsp_node=int(rsp[1:]), rsp_dir=3, ref_node=2, ref_dir=3,
            data=H[:, i, 0], x=f, abscissa_spacing=1, abscissa_spec_data_type=18,
            ordinate_spec_data_type=8, orddenom_spec_data_type=13), mode="add")
    out = tmp_path / "frf.mcap"
    assert main(["import", "uff", str(src), "--frf", "--quantity", "displacement", "--units",
                 "N,m", "--collocated", "2+Z=2+Z", "--out", str(out)]) == 0
    got = identify(harness.read_experiment(out), order=6, n_markov=400)
    ref = identify(harness.simulate_experiment(scene, method="exact", dt=0.1, n_samples=400),
                   order=6)
    np.testing.assert_allclose(got.cbsi.omega2, ref.cbsi.omega2, rtol=1e-3)
    np.testing.assert_allclose(got.cbsi.xi, ref.cbsi.xi, rtol=2e-2)
    assert got.corrected is not None


def test_every_option_error_field_has_a_flag():
    """Whatever fields a library error names, the CLI names a flag for each (and no field
    falls through as its bare name)."""
    from hypothesis import given
    from hypothesis import strategies as st

    from harness.cli.import_data import FLAGS, flag_error
    from harness.data.lab_import import ImportOptionError, ImportOptions

    fields = [f for f in ImportOptions.__dataclass_fields__ if f in FLAGS] + ["frf"]
    # every flag translates a real ImportOptions field (or import_uff's frf): a renamed
    # field would otherwise reach the user under its bare name
    assert set(FLAGS) <= set(fields)

    @given(st.lists(st.sampled_from(fields), min_size=1, max_size=4, unique=True))
    def check(named):
        said = str(flag_error(ImportOptionError("bad option", fields=named)))
        assert said.startswith("bad option [command line: ")
        assert all(FLAGS[f] in said for f in named)

    check()
