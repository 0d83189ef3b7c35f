"""Every user error of the ``crp`` command is one line on stderr, exit status 2: it names the
argument, the value and what is allowed; never a traceback."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from bridge.cli import main


def _one_line_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["sitl", "--out", "udpout:127.0.0.1:99999"], ["--out", "99999", "[1, 65535]"]),
        (["onboard", "--connect", "udpin:127.0.0.1:70000"], ["--connect", "70000", "[1, 65535]"]),
        (["sitl", "--out", "bogus:thing"], ["--out", "'bogus:thing'", "udpin:HOST:PORT"]),
        (["onboard", "--connect", "/dev/ttyUSB0:fast"], ["--connect", "baud rate", "'fast'"]),
        (["onboard", "--connect", "udpin:127.0.0.1:1", "--system-id", "0"], ["--system-id"]),
        (["sweep", "--jobs", "0"], ["--jobs", "got 0", "[1, "]),
        (["montecarlo", "--trials", "x"], ["--trials", "'x'"]),
        (["replay", "no-such.tlog"], ["no-such.tlog", "no such file"]),
        (["simulate", "--speeed", "1"], ["unrecognized arguments", "--speeed"]),
        (["gap", "--features", "missing.csv"], ["--features", "missing.csv", "no such file"]),
    ],
)
def test_bad_arguments(argv, needles, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    _one_line_error(capsys, *needles)


def _blocker(tmp_path):
    """A file where an output folder would have to be."""
    f = tmp_path / "a-file"
    f.write_text("x")
    return f


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--preset", "fig3-4", "--out", "{f}/sub"],
        ["sweep", "--out", "{f}"],
        ["demo", "--out", "{f}/demo"],
        ["sitl", "--tlog", "{f}/run.tlog"],
        ["onboard", "--connect", "udpin:127.0.0.1:14540", "--tlog", "{f}/rec.tlog"],
        ["montecarlo", "--out", "{f}"],
        ["reconstruct", "--csv", "{f}/r.csv"],
    ],
)
def test_output_path_that_cannot_be_created(argv, tmp_path, capsys):
    f = _blocker(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main([a.format(f=f) for a in argv])
    assert exc.value.code == 2
    _one_line_error(capsys, str(f))


def test_replay_output_that_cannot_be_created(tmp_path, capsys):
    log = tmp_path / "in.tlog"
    log.write_bytes(b"")
    f = _blocker(tmp_path)
    with pytest.raises(SystemExit):
        main(["replay", str(log), "--out", f"{f}/out.tlog"])
    _one_line_error(capsys, "--out", "is a file, not a folder")


def test_output_folder_deleted_after_parsing_is_still_one_line(tmp_path, capsys, monkeypatch):
    """What only fails when the file is written (a race, a full disk) is caught at the top."""
    import sitl.studies.commands as commands

    def failing(args):
        raise PermissionError(13, "Permission denied", str(tmp_path / "x.png"))

    monkeypatch.setattr(commands, "simulate", failing)
    assert main(["simulate", "--preset", "fig3-4"]) == 2
    _one_line_error(capsys, "x.png", "Permission denied")


def test_misspelt_effect_of_synthetic_logs(tmp_path, capsys):
    assert main(["study", "synthetic-logs", str(tmp_path), "--effect", "rotor-dragg"]) == 2
    _one_line_error(capsys, "'rotor-dragg'", "rotor-drag")
    assert main(["study", "synthetic-logs", str(tmp_path), "--effect", "rotor-drag",
                 "--value", "coef=1"]) == 2  # fmt: skip
    _one_line_error(capsys, "'coef=1'", "coefficient")


@pytest.mark.parametrize(
    ("argv", "package", "extra"),
    [
        (["simulate", "--preset", "fig3-4", "--no-plot"], "numba", "sim"),
        (["sitl", "--duration", "0.1"], "numba", "sim"),
        (["reconstruct", "--vehicle", "spiri", "--quiet"], "numba", "sim"),
        (["simulate", "--preset", "fig3-4", "--duration", "0.05"], "matplotlib", "sim"),
        (["demo", "--duration", "0.1"], "numba", "sim"),
    ],
)
def test_onboard_only_install_names_the_missing_extra(argv, package, extra, tmp_path):
    """On a companion computer with only the onboard dependencies, a simulator command says
    which package is missing and the pip command that brings it. Emulated by blocking the
    package's import in a fresh interpreter."""
    code = (
        "import sys\n"
        f"sys.modules[{package!r}] = None\n"
        "from bridge.cli import main\n"
        f"sys.exit(main({argv!r}))\n"
    )
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       env=env, timeout=120)  # fmt: skip
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert f"'{package}'" in err and f"pip install 'crp[{extra}]'" in err, err


def test_dask_scheduler_that_cannot_be_reached(capsys):
    pytest.importorskip("distributed")
    import dask

    from bridge.links import free_udp_port

    url = f"tcp://127.0.0.1:{free_udp_port()}"
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):  # Dask's own setting
        code = main(["reconstruct", "--vehicle", "spiri", "--scheduler", url, "--quiet"])
    assert code == 2
    _one_line_error(capsys, "--scheduler", url)


def test_synthetic_logs_runs_on_the_workers_it_is_given(tmp_path, capsys):
    # the command takes the studies' --jobs/--scheduler (it once failed on a missing args.jobs)
    out = tmp_path / "logs"
    assert main(["study", "synthetic-logs", str(out), "--trials", "3", "--jobs", "1"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "manifest.toml", "t01.tlog", "t02.tlog", "t03.tlog"
    ]  # fmt: skip
    assert "wrote 3 trials" in capsys.readouterr().out


# The bad values a new user tried (issue 28): each is refused as the arguments are parsed,
# before any work, in one line naming the argument, the value and what is allowed.
BAD_VALUES = [
    (["study", "indicators", "--trials", "2", "--jobs", "100000"], ["--jobs", "100000", "cores"]),
    (["sweep", "--jobs", "100000"], ["--jobs", "100000"]),
    (["sweep", "--zeta-step", "1e-9"], ["--zeta-step", "1e-9", "[0.01, 180] deg"]),
    (["sweep", "--zeta-step", "nan"], ["--zeta-step", "'nan'"]),
    (["sweep", "--duration", "-1"], ["--duration", "'-1'", "(0, 600] s"]),
    (["sweep", "--speeds", "1,inf"], ["--speeds", "finite"]),
    (["sweep", "--zeta-min", "10", "--zeta-max", "-10"], ["--zeta-min <= --zeta-max"]),
    (
        [
            "sweep",
            "--zeta-step",
            "0.01",
            "--zeta-min",
            "-90",
            "--zeta-max",
            "90",
            "--psi",
            "0,5,10,15,20,25,30",
        ],
        ["trials", "at most 1,000,000", "--zeta-step"],
    ),
    (["demo", "--duration", "nan"], ["--duration", "'nan'"]),
    (["demo", "--duration", "-1"], ["--duration", "'-1'"]),
    (["demo", "--duration", "1e9"], ["--duration", "'1e9'", "(0, 600] s"]),
    (["sitl", "--duration", "nan"], ["--duration", "'nan'"]),
    (["sitl", "--duration", "-1"], ["--duration", "'-1'"]),
    (["sitl", "--lockstep-timeout", "0"], ["--lockstep-timeout", "'0'"]),
    (["sitl", "--wall-distance", "inf"], ["--wall-distance", "'inf'"]),
    (["onboard", "--connect", "udpin:127.0.0.1:1", "--duration", "nan"], ["--duration", "'nan'"]),
    (["onboard", "--connect", "udpin:127.0.0.1:1", "--duration", "-1"], ["--duration", "'-1'"]),
    (
        ["onboard", "--connect", "udpin:127.0.0.1:1", "--system-id", "0"],
        ["--system-id", "[1, 255]", "got 0"],
    ),
    (
        ["onboard", "--connect", "udpin:127.0.0.1:1", "--target-component", "256"],
        ["--target-component", "[1, 255]"],
    ),
    (["montecarlo", "--seed", "-1"], ["--seed", "got -1", "[0, 4294967295]"]),
    (["montecarlo", "--trials", "0"], ["--trials", "at least 1"]),
    (["simulate", "--zeta", "10", "--speed", "nan"], ["speed nan m/s", "(0, 20]"]),
    (["simulate", "--zeta", "400", "--speed", "1"], ["zeta 400.0°", "(-90°, 90°)"]),
    (["simulate", "--record-dt", "0"], ["--record-dt", "'0'"]),
    (["study", "indicators", "--seed", "x"], ["--seed", "'x'"]),
    (["replay", "pyproject.toml", "--min-rate", "inf"], ["--min-rate", "'inf'"]),
]


@pytest.mark.parametrize(("argv", "needles"), BAD_VALUES, ids=[" ".join(a) for a, _ in BAD_VALUES])
def test_bad_values_are_refused_before_work(argv, needles, capsys, monkeypatch):
    from sitl.runner import Runner

    def no_work(*args, **kwargs):
        raise AssertionError(f"crp {' '.join(argv)} started its trials")

    monkeypatch.setattr(Runner, "map", no_work)
    code = None
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    _one_line_error(capsys, *needles)


def test_a_file_that_is_not_utf8_names_the_file(tmp_path, capsys):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("# vitesse d'approche \xe9\nspeed = 1.0\n".encode("latin-1"))
    assert main(["simulate", "--preset", str(bad), "--no-plot"]) == 2
    _one_line_error(capsys, "latin1.toml", "not UTF-8")
