"""Bad input to softarm run, report, dbc and budget (issue 14): exit 2, one line that names the
field and its source (``--option`` or ``file:key``), no traceback, and the previous run's
files untouched; Ctrl-C ends a run with exit 130 and keeps the last complete run; a genuine
internal error keeps its traceback; no scenario table, however odd, raises anything but a
ValueError."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil_sim import cli
from hil_sim.faults import FAULT_TYPES
from hil_sim.run_schema import RUN_FIELDS
from hil_sim.scenario import config_from_tables
from host.bus.log_reader import read_log

ROOT = Path(__file__).resolve().parents[1]
DBC = str(ROOT / "dbc" / "softarm.dbc")


@pytest.fixture(scope="module")
def last_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, bytes]]:
    """A complete short run in OUT, and the bytes of every file it wrote."""
    out = tmp_path_factory.mktemp("last") / "out"
    assert cli.main(["run", "--duration", "0.5", "--quiet", "--no-figures",
                     "--out", str(out)]) in (0, 1)
    return out, {p.name: p.read_bytes() for p in out.iterdir()}


def one_error_line(capsys: pytest.CaptureFixture[str], command: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"softarm {command}: error: "), err
    return err[0]


SCENARIOS = [
    ('[run]\nloss = "high"\n', "{f}:run.loss: must be a number"),
    ('[run]\nlatency_ms = "x"\n', "{f}:run.latency_ms: must be a number"),
    ('[run]\nclock_drift_ppm = "x"\n', "{f}:run.clock_drift_ppm: must be a number"),
    ("run = 5\n", "{f}:run: must be a table"),
    ("", "{f}: no [run] table"),
    ('[run]\nfd = "yes"\n', "{f}:run.fd: must be true or false"),
    ('[run]\nfirmware = "rust"\n', "{f}:run.firmware: must be one of"),
    ('[run]\nplant_kernel = "fortran"\n', "{f}:run.plant_kernel: must be one of"),
    ("[run]\nkinematic_period_ms = 100000\n", "{f}:run.kinematic_period_ms: must be in [1, 1000]"),
    ("[run]\nstart_delay_s = 1e9\n", "{f}:run.start_delay_s: must be in [0, 3600] s"),
    ("[run]\nstart_delay_s = 30.0\nduration_s = 10.0\n",
     "{f}:run.start_delay_s: the host starts the arm at 30 s"),
    ("[run]\nmodules = 3\n[[faults]]\ntype = \"stuck_sensor\"\nmodule = 7\n",
     "{f}:faults[0].module: must be in 1..3"),
    ("[run]\nmodules = 3\n[[faults]]\ntype = \"node_dropout\"\nnode = \"MODULE_07\"\n",
     "{f}:faults[0].node: 'MODULE_07' is not a node of this arm"),
    ("[run]\nduration_s = 5.0\n[[faults]]\ntype = \"tracker_dropout\"\nstart_s = 9.0\n",
     "{f}:faults[0].start_s: 9 s is not before the run ends"),
    ("[run]\n[[faults]]\ntype = \"iid_loss\"\np = \"high\"\n", "{f}:faults[0].p"),
    ("[run]\ntarget = [5, 5, 5]\n", "{f}:run.target: (5.0, 5.0, 5.0) m is out of reach"),
    ("[run]\ntarget = [0, 0, 0]\n", "{f}:run.target: (0.0, 0.0, 0.0) m is out of reach"),
    ("[run]\ntarget = [0.1, 0.2]\n", "{f}:run.target: expected three finite numbers"),
    ("[run]\nmodules = 1\n", "run.target (default): (0.0723, -0.175, 0.574) m is out of reach "
                            "of 1 module(s) ({f}:run.modules)"),
    ("[run]\nseed = -1\n", "{f}:run.seed: must be in [0, 4294967295]"),
    ("[run]\nspeed = 2\n", "{f}: [run] has unknown field(s) ['speed']"),
    ('[run]\nstrategy = "formation"\n[formation]\np_ref = "abc"\n',
     "{f}:formation.p_ref: must be 3 rows"),
    ('[run]\nstrategy = "formation"\ntarget = [0.5, 0.5, 0.5]\n[formation]\n'
     'p_ref = [[0.0, 0.0, 0.2], [0.0, 0.0, 0.2], [0.0, 0.0, 0.2]]\n',
     "{f}:run.target: (0.5, 0.5, 0.5) m is out of reach of 3 module(s) (run.modules (default)): "
     "further than 0.800 m"),
    ('[run]\nstrategy = "formation"\ntarget = [0.0, 0.0, 0.1]\n',
     "{f}:run.target: (0.0, 0.0, 0.1) m is out of reach of 3 module(s) (run.modules (default)): "
     "no feasible formation found"),
    ("[run\n", "{f}: not valid TOML"),
    ('[run]\nstrategy = "formation"\n[formation]\n'
     'p_ref = [[0, 0, 0.3], [0, 0, 0.3], [0, 0, 0.3]]\n',
     "{f}:formation.p_ref[0]: (0.0, 0.0, 0.3) m is further than a module reaches"),
    ('[run]\nstrategy = "formation"\n[formation]\np_reff = 1\n',
     "{f}:formation: unknown field(s) ['p_reff']"),
    ('[run]\nstrategy = "formation"\n[formation]\nheld = "yes"\n',
     "{f}:formation.held: must be true or false, got 'yes'"),
    ('[run]\nstrategy = "formation"\n[formation]\nheld = true\n'
     'p_ref = [[0, 0, 0.2], [0, 0, 0.2], [0, 0, 0.2]]\n',
     "{f}:formation.held: draws the references; p_ref gives them"),
    ('[run]\nstrategy = "formation"\ngravity = "upright"\n[formation]\nheld = true\n',
     "{f}:formation.held: the references are checked on the hanging plant; this run's gravity "
     "is 'upright'"),
    ('[run]\n[[faults]]\ntype = "babbler"\ncan_id = 100\nrate_hz = 10.0\n',
     "{f}:faults[0].channel: a Babbler needs the arbitrated arm bus"),
    ('[run]\n[[faults]]\ntype = "babbler"\ncan_id = 100\nrate_hz = 10.0\nchannel = "arm"\n'
     'node = "MODULE_01"\n', "{f}:faults[0].node: 'MODULE_01' is a node of this arm"),
    ('[run]\n[[faults]]\ntype = "babbler"\ncan_id = 100\nrate_hz = 10.0\nchannel = "arm"\n'
     'data = ["a"]\n', "{f}:faults[0].data: must be a list of byte values 0..255"),
    ('[run]\n[[faults]]\ntype = "latency"\nlatency_s = 1e9\n',
     "{f}:faults[0].latency_s: must be in [0, 1] s"),
    ('[run]\n[[faults]]\ntype = "latency"\nlatency_s = 0.01\nkeep_order = "no"\n',
     "{f}:faults[0].keep_order: must be true or false"),
    ('[run]\n[[faults]]\ntype = "iid_loss"\np = 0.1\nframes = [1]\n',
     "{f}:faults[0].frames: must be two integers"),
    ('[run]\n[[faults]]\ntype = "iid_loss"\np = 0.1\nchannel = "can9"\n',
     "{f}:faults[0].channel: must be one of arm, hil"),
    ('[run]\n[[faults]]\ntype = "noise_burst"\nsigma = 1e300\n',
     "{f}:faults[0].sigma: must be in [0, 1] m"),
    ('[run]\n[[faults]]\ntype = "stuck_sensor"\nsensor = "imu"\n',
     "{f}:faults[0].sensor: must be one of tip_position"),
]


@pytest.mark.parametrize(("text", "message"), SCENARIOS)
def test_bad_scenario_file_is_one_line_naming_file_and_key(
        text: str, message: str, tmp_path: Path, last_run, capsys) -> None:
    out, before = last_run
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code = cli.main(["run", str(path), "--duration", "0.3", "--quiet", "--no-figures",
                     "--out", str(out)])
    assert code == 2
    assert message.format(f="bad.toml") in one_error_line(capsys, "run")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_scenario_that_is_a_folder_or_not_text(tmp_path: Path, capsys) -> None:
    assert cli.main(["run", str(tmp_path), "--quiet"]) == 2
    assert "is a folder, not a scenario file" in one_error_line(capsys, "run")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00[run]")
    assert cli.main(["run", str(binary), "--quiet"]) == 2
    assert "binary.toml: not UTF-8 text" in one_error_line(capsys, "run")


OPTIONS = [
    (["--seed", "-1"], "--seed: must be in [0, 4294967295], got -1"),
    (["--duration", "1e12"], "--duration: must be in [0.001, 3600] s"),
    (["--latency-ms", "1e9"], "--latency-ms: must be in [0, 1000] ms"),
    (["--latency-ms", "5", "--jitter-ms", "6"], "--jitter-ms: must be <= the latency (5 ms, "
                                                "--latency-ms)"),
    (["--modules", "1"], "paper_3_consensus.toml:run.target: (0.0723, -0.175, 0.574) m is out "
                         "of reach of 1 module(s) (--modules)"),
    (["--target", "5,5,5"], "--target: (5.0, 5.0, 5.0) m is out of reach of 3 module(s) "
                            "(paper_3_consensus.toml:run.modules)"),
    (["--target", "0,0,0"], "--target: (0.0, 0.0, 0.0) m is out of reach"),
    (["--target", "1,x,2"], "--target: expected three numbers"),
    (["--loss", "nan"], "--loss: must be finite"),
    (["--modules", "65"], "--modules: must be in [1, 64]"),
    (["--bitrate", "123"], "--bitrate: must be one of 125000, 250000, 500000, 1000000"),
]


@pytest.mark.parametrize(("args", "message"), OPTIONS)
def test_bad_option_is_one_line_naming_the_option(args: list[str], message: str, last_run,
                                                   capsys) -> None:
    out, before = last_run
    assert cli.main(["run", *args, "--quiet", "--no-figures", "--out", str(out)]) == 2
    assert message in one_error_line(capsys, "run")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


COMMAND_OPTIONS = [
    (["launch", "--kinematic-hz", "0", "--duration", "1"], "--kinematic-hz: must be in [1, 1000]"),
    (["launch", "--dynamic-hz", "nan", "--duration", "1"], "--dynamic-hz: must be finite"),
    (["launch", "--plant-dt-ms", "0", "--duration", "1"], "--plant-dt-ms: must be in [0.01, 100]"),
    (["launch", "--timeout-cycles", "0", "--duration", "1"], "--timeout-cycles: must be in"),
    (["launch", "--tolerance-mm", "nan", "--duration", "1"], "--tolerance-mm: must be finite"),
    (["calibrate", "--kinematic-hz", "0"], "--kinematic-hz: must be in [1, 1000]"),
    (["node", "--index", "1", "--modules", "3", "--duration", "nan"], "--duration: must be finite"),
    (["node", "--index", "1", "--modules", "3", "--seed", "-1"], "--seed: must be in"),
    (["node", "--index", "1", "--modules", "3", "--fault-latency-ms", "1e9"],
     "--fault-latency-ms: must be in [0, 1000] ms"),
    (["plant", "--modules", "3", "--seed", "-1"], "--seed: must be in"),
    (["demo", "--duration", "1e12"], "--duration: must be in [0.001, 3600] s"),
    (["demo", "--seed", "-1"], "--seed: must be in"),
    (["demo", "--target", "5,5,5"], "--target: (5.0, 5.0, 5.0) m is out of reach"),
    (["log", "--interface", "virtual", "--data-bitrate", "nan", "x.log"],
     "--data-bitrate: must be finite"),
]


@pytest.mark.parametrize(("args", "message"), COMMAND_OPTIONS)
def test_other_commands_bad_options_are_one_line(args: list[str], message: str,
                                                capsys) -> None:
    assert cli.main(args) == 2
    assert message in one_error_line(capsys, args[0])


def test_report_numbers_and_log_outputs(tmp_path: Path, last_run, capsys) -> None:
    log = str(last_run[0] / "arm.log")
    for option, value, message in (("--jitter-ms", "nan", "must be finite"),
                                   ("--data-bitrate", "inf", "must be finite"),
                                   ("--window-ms", "inf", "must be finite")):
        assert cli.main(["report", log, "--dbc", DBC, option, value]) == 2
        assert f"{option}: {message}" in one_error_line(capsys, "report")
    assert cli.main(["log", "--interface", "virtual", str(tmp_path / "no" / "x.log")]) == 2
    assert "out: no folder" in one_error_line(capsys, "log")
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    assert cli.main(["node", "--index", "1", "--modules", "3", "--out", str(a_file)]) == 2
    assert "--out: " in one_error_line(capsys, "node")


def test_out_that_is_a_file_or_cannot_be_made(tmp_path: Path, capsys) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("keep me")
    assert cli.main(["run", "--out", str(a_file), "--quiet"]) == 2
    assert f"--out: {a_file} is a file, not a folder" in one_error_line(capsys, "run")
    assert a_file.read_text() == "keep me"
    assert cli.main(["run", "--out", str(a_file / "sub" / "out"), "--quiet"]) == 2
    assert "--out: cannot create" in one_error_line(capsys, "run")


def test_tool_outputs_that_cannot_be_written(tmp_path: Path, last_run, capsys) -> None:
    out, _ = last_run
    log = str(out / "arm.log")
    assert cli.main(["report", log, "--dbc", DBC, "--json", str(tmp_path / "no" / "r.json"),
                     "--quiet"]) == 2
    assert "--json: no folder" in one_error_line(capsys, "report")
    assert cli.main(["report", log, "--dbc", DBC, "--json", str(tmp_path), "--quiet"]) == 2
    assert "--json: " in one_error_line(capsys, "report")
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    assert cli.main(["dbc", "--out", str(a_file)]) == 2
    assert "--out: " in one_error_line(capsys, "dbc")
    assert cli.main(["budget", "--dbc", DBC, "--modules", "3", "--jitter-ms", "nan"]) == 2
    assert "--jitter-ms: must be a finite number >= 0, got nan" in one_error_line(capsys,
                                                                                  "budget")


def test_an_internal_error_keeps_its_traceback(monkeypatch) -> None:
    from hil_sim import closed_loop

    def broken(self, progress=None):
        raise RuntimeError("a bug in the loop")

    monkeypatch.setattr(closed_loop.ClosedLoop, "run", broken)
    with pytest.raises(RuntimeError, match="a bug in the loop"):
        cli.main(["run", "--duration", "0.5", "--quiet", "--no-figures"])


def test_ctrl_c_ends_a_run_with_130_and_keeps_the_last_complete_one(last_run,
                                                                    tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "marker").write_text("the last complete run")
    # Ctrl-C's default action in the child whatever this process inherited (a suite started
    # in the background by a script has SIGINT ignored, and Python then installs no handler)
    proc = subprocess.Popen([sys.executable, "-m", "hil_sim.cli", "run", "--duration", "60",
                             "--quiet", "--no-figures", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    staging = out.with_name(f".out.staging-{proc.pid}")
    deadline = time.monotonic() + 60
    while not (staging / "arm.log").exists() or (staging / "arm.log").stat().st_size < 10_000:
        assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert stderr == "softarm run: interrupted\n"
    assert sorted(p.name for p in out.iterdir()) == ["marker"]
    stopped = out.with_name("out.interrupted")
    summary = json.loads((stopped / "summary.json").read_text())
    assert summary["interrupted"] is True and 0 < summary["arm_time_s"] < 60
    frames = [len(read_log(stopped / name).frames) for name in ("arm.log", "arm.blf",
                                                                 "arm.asc")]
    assert frames[0] > 0 and frames[0] == frames[1] == frames[2]
    assert not staging.exists()


# --- no traceback, whatever the tables say -----------------------------------------------
VALUES = st.one_of(st.integers(-10**12, 10**12), st.floats(allow_nan=True),
                   st.text(max_size=8), st.booleans(), st.none(),
                   st.lists(st.floats(-2, 2), max_size=4),
                   st.lists(st.integers(-3, 3), max_size=4),
                   st.dictionaries(st.text(max_size=4), st.integers(), max_size=2))
FIELD_VALUES = st.one_of(VALUES, st.sampled_from(["consensus", "formation", "path", "paper",
                                                  "upright", 3, 0.5, 1_000_000, True]))
RUN_TABLES = st.dictionaries(st.sampled_from(sorted(RUN_FIELDS) + ["extra"]), FIELD_VALUES,
                             max_size=5)
FAULT_TABLES = st.lists(st.fixed_dictionaries(
    {"type": st.sampled_from(sorted(FAULT_TYPES))},
    optional={"start_s": VALUES, "end_s": VALUES, "p": VALUES, "module": VALUES,
              "node": VALUES, "latency_s": VALUES, "channel": VALUES, "ids": VALUES,
              "data": VALUES, "rate_hz": VALUES, "sigma": VALUES, "sensor": VALUES,
              "frames": VALUES, "keep_order": VALUES, "can_id": VALUES, "n_bits": VALUES,
              "mode": VALUES, "per_receiver": VALUES, "senders": VALUES, "jitter_s": VALUES,
              "loss": VALUES, "mean_burst": VALUES}),
    max_size=2)
TABLES = st.fixed_dictionaries(
    {"run": st.one_of(RUN_TABLES, VALUES)},
    optional={"faults": st.one_of(FAULT_TABLES, VALUES),
              "formation": st.one_of(st.dictionaries(st.sampled_from(["p_ref", "seed"]),
                                                     VALUES, max_size=2), VALUES),
              "agent": st.one_of(st.dictionaries(st.sampled_from(["gain", "plan"]), VALUES,
                                                 max_size=1), VALUES),
              "extra": VALUES})


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(TABLES)
def test_random_scenario_tables_never_raise_anything_but_a_value_error(tables: dict) -> None:
    try:
        config_from_tables(tables, "random.toml")
    except ValueError as exc:
        assert str(exc) and "\n" not in str(exc)


def test_a_complete_run_replaces_only_its_own_files_in_out(tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "out"
    (out / "notes").mkdir(parents=True)
    (out / "keep.txt").write_text("the user's")
    (out / "summary.json").write_text("{}")  # an earlier run's: replaced
    assert cli.main(["run", "--duration", "0.5", "--quiet", "--no-figures",
                     "--out", str(out)]) in (0, 1)
    assert (out / "keep.txt").read_text() == "the user's" and (out / "notes").is_dir()
    assert json.loads((out / "summary.json").read_text())["duration_s"] == 0.5
    assert not list(tmp_path.glob(".out.*"))
    monkeypatch.chdir(out)
    assert cli.main(["run", "--duration", "0.5", "--quiet", "--no-figures",
                     "--out", "."]) in (0, 1)
    assert (out / "keep.txt").exists() and (out / "arm.log").stat().st_size > 0


def test_softarm_traceback_shows_where_a_value_error_came_from(monkeypatch) -> None:
    monkeypatch.setenv("SOFTARM_TRACEBACK", "1")
    with pytest.raises(ValueError, match="--seed"):
        cli.main(["run", "--seed", "-1", "--quiet"])
