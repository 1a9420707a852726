"""lqtrack-controller as a user meets it: flags, PLANT.toml errors, --check, atomic logs.
Every refusal is one line on stderr naming the flag, file, line or key, exit status 2, and no
log left behind."""

from __future__ import annotations

import os
import shutil
import signal
import stat
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from lqtrack.errors import RuntimeFault
from lqtrack.run.runner import find_controller, read_log, run_controller
from runtime_support import hydraulic_toml, p_tables, plant_file, ramp, write

EXE = str(find_controller())


@pytest.fixture()
def files(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(50, 0.5), 8.0))
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml())
    return tmp_path, tables, plant


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([EXE, *map(str, args)], capture_output=True, text=True, check=False)


def assert_refused(proc: subprocess.CompletedProcess[str], part: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("lqtrack-controller: ") and part in lines[0], lines[0]
    assert "Traceback" not in proc.stderr


def test_help():
    proc = run("--help")
    assert proc.returncode == 0
    assert "--tables FILE" in proc.stdout and "--stats-interval" in proc.stdout


RUN = ["--tables", "{t}", "--plant", "{p}", "--log", "{l}"]


@pytest.mark.parametrize("argv,part", [
    ([], "missing --tables FILE"),
    (["--tables"], "--tables needs a value"),
    (["--bogus"], "unknown option '--bogus'"),
    (["stray"], "unexpected argument 'stray'"),
    (["--tables", "{t}", "--plant", "{p}"], "missing --log LOG.csv"),
    (["--tables", "{t}", "--log", "{l}"], "missing --plant PLANT.toml"),
    ([*RUN, "--tables", "{t}"], "--tables given twice"),
    ([*RUN, "--duration", "-1"],
     "--duration '-1': expected a number of seconds > 0"),
    ([*RUN, "--duration", "abc"], "--duration 'abc'"),
    ([*RUN, "--duration", "nan"], "--duration 'nan'"),
    ([*RUN, "--duration", "1e300"], "--duration '1e300'"),
    ([*RUN, "--stats-interval", "0"],
     "--stats-interval '0'"),
    ([*RUN, "--realtime", "--realtime"],
     "--realtime given twice"),
    (["--tables", "", "--plant", "{p}", "--log", "{l}"], "--tables: empty file name"),
    (["--check", "{t}", "--log", "{l}"], "--check takes only a table file"),
    (["--tables", "{tmp}/missing.lqt", "--plant", "{p}", "--log", "{l}"], "missing.lqt"),
    (["--tables", "{t}", "--plant", "{tmp}/missing.toml", "--log", "{l}"],
     "missing.toml: cannot open"),
    (["--tables", "{t}", "--plant", "{p}", "--log", "{tmp}/no/such/dir/log.csv"],
     "cannot create the log"),
])
def test_flag_errors(files, argv, part):
    tmp, tables, plant = files
    subst = {"t": tables, "p": plant, "l": tmp / "log.csv", "tmp": tmp}
    proc = run(*[a.format(**subst) for a in argv])
    assert_refused(proc, part.format(**subst))
    assert not (tmp / "log.csv").exists()
    assert [p.name for p in tmp.iterdir() if p.name.startswith("log.csv")] == []


PLANT_CASES = [
    ('[plant]\nkind = "hydraulic"\nzeta = -0.3\n[controller]\nrate_hz = 100.0\n',
     "plant.toml:3: plant.zeta = -0.3, expected a finite number > 0"),
    ('[plant]\nkind = "hydraulic"\n[controller]\nrate = 100.0\n',
     "plant.toml:4: unknown key controller.rate (expected one of: rate_hz,"),
    ('[plant]\nkind = "hydraulic"\n[controller]\n', "plant.toml: missing key controller.rate_hz"),
    ('[plant]\nkind = "hydraulic"\n', "missing key controller.rate_hz"),
    ("", "plant.toml: missing key plant.kind"),
    ('[plant]\nkind = "steam"\n', 'plant.toml:2: plant.kind = "steam", expected one of'),
    ('[plant]\nkind = "hydraulic"\nomega_h = "fast"\n', "plant.toml:3: plant.omega_h is a string"),
    ('[plant]\nkind = "hydraulic"\nK = [1.0, 2.0]\n',
     "plant.toml:3: plant.K has 2 values, expected one value or an array of 1 (one per axis)"),
    ('[plant]\nkind = "hydraulic"\nasymmetry = 1.0\n',
     "plant.asymmetry = 1.0, expected a number in (-1, 1)"),
    ('[plant]\nkind = "hydraulic"\n[controller]\nrate_hz = 100.0\nat_end = "loop"\n',
     'plant.toml:5: controller.at_end = "loop", expected one of "hold", "stop", "repeat"'),
    ('[plant]\nkind = "hydraulic"\n[controller]\nrate_hz = 1000.0\n',
     "T = 0.01 s, controller period 0.001 s"),
    ('[plant]\nkind = "hydraulic"\naxes = 2\n[controller]\nrate_hz = 100.0\n', "axes"),
    ('[plant]\nkind = "hydraulic"\nsense = "state"\n[controller]\nrate_hz = 100.0\n', "feedback"),
    ('[plant]\nkind = "two_link_arm"\n[controller]\nrate_hz = 100.0\n', "axes"),
    ('[plant]\nkind = "hydraulic"\n[card]\nnoise_std = -1.0\n',
     "plant.toml:4: card.noise_std = -1"),
    ('[plant]\nkind = "hydraulic"\n[card]\nbits = 12\n', "plant.toml:4: unknown key card.bits"),
    ('[plant]\nkind = "hydraulic"\n[[card.fault]]\nkind = "gremlin"\ntick = 3\n',
     'plant.toml:4: card.fault[0].kind = "gremlin"'),
    ('[plant]\nkind = "hydraulic"\n[[card.fault]]\nkind = "nan"\ntick = -3\n',
     "plant.toml:5: card.fault[0].tick = -3, expected an integer >= 0"),
    ('[plant]\nkind = "hydraulic"\n[[card.stall]]\ntick = 3\nseconds = 60\n',
     "card.stall[0].seconds = 60, expected a number in (0, 10] s"),
    ('[plant]\nkind = "hydraulic"\n[controller]\nrate_hz = 100.0\n[faults]\nreaction = "panic"\n',
     'plant.toml:6: faults.reaction = "panic"'),
    ('[plant]\nkind = "hydraulic"\n[controller]\nrate_hz = 100.0\n[faults]\ndropout_limit = 1.5\n',
     "plant.toml:6: faults.dropout_limit is a float, expected an integer >= 0"),
    ('[plant]\nkind = "hydraulic"\n[controller]\nrate_hz = 100.0\n[faults]\nwatchdog_limit = 0\n',
     "plant.toml:6: faults.watchdog_limit = 0"),
    ('[plant]\nkind = "hydraulic"\n[controller]\nrate_hz = 100.0\n'
     '[faults]\npost_fault_time = inf\n', "plant.toml:6: faults.post_fault_time = inf"),
    ('[plant]\nkind = "hydraulic"\n[controller]\nrate_hz = 100.0\nu_max = 0\n',
     "plant.toml:5: controller.u_max = 0, expected a number > 0 or inf"),
    ('[plant]\nkind = "hydraulic"\nkind = "lti"\n', "plant.toml:3: key kind defined twice"),
    ('[plant]\nkind = "hydraulic"\n[plant]\n', "plant.toml:3: table [plant] defined twice"),
    ('[plant]\nkind = "hydraulic\n', "plant.toml:2: unterminated string"),
    ('[plant\nkind = "hydraulic"\n', "plant.toml:1: unexpected"),
    # inline tables are read now (issue 15 §4); a malformed one still names its line
    ('plant = {kind = "hydraulic",}\n', "plant.toml:1: trailing comma in an inline table"),
    ('[plant]\nkind = "lti"\nA = [[0.0, 1.0], [0.0, 0.0]]\nB = [[0.0], [1.0], [2.0]]\n',
     "plant.toml:4: plant.B has 3 rows, expected 2"),
]


@pytest.mark.parametrize("text,part", PLANT_CASES)
def test_plant_toml_errors(files, text, part):
    tmp, tables, _ = files
    plant = plant_file(tmp / "plant.toml", text)
    proc = run("--tables", tables, "--plant", plant, "--log", tmp / "log.csv")
    assert_refused(proc, part)
    assert not (tmp / "log.csv").exists()


@pytest.mark.parametrize("data,part", [
    (b"", "plant.toml: missing key plant.kind"),
    (b"\xff\xfe[\x00p\x00", "plant.toml:1: not valid UTF-8"),
    (b"[plant]\nkind = \"hydraulic\"\x00\n", "plant.toml:2: NUL byte"),
    (bytes(range(256)), "plant.toml:2: not valid UTF-8 (byte 0x80 at offset 128)"),
])
def test_plant_toml_bad_bytes(files, data, part):
    tmp, tables, _ = files
    (tmp / "plant.toml").write_bytes(data)
    proc = run("--tables", tables, "--plant", tmp / "plant.toml", "--log", tmp / "log.csv")
    assert_refused(proc, part)
    assert not (tmp / "log.csv").exists()


def test_plant_path_is_a_directory(files):
    tmp, tables, _ = files
    proc = run("--tables", tables, "--plant", tmp, "--log", tmp / "log.csv")
    assert_refused(proc, str(tmp))


def test_damaged_table_is_refused(files):
    tmp, tables, plant = files
    data = bytearray(tables.read_bytes())
    data[-1] ^= 0xFF
    (tmp / "bad.lqt").write_bytes(bytes(data))
    proc = run("--tables", tmp / "bad.lqt", "--plant", plant, "--log", tmp / "log.csv")
    assert_refused(proc, "CRC-32")
    assert not (tmp / "log.csv").exists()


def test_check(files):
    tmp, tables, plant = files
    proc = run("--check", tables)
    assert proc.returncode == 0 and "OK" in proc.stdout and "p_feedback" in proc.stdout
    proc = run("--check", tables, "--plant", plant)
    assert proc.returncode == 0 and "runs on" in proc.stdout
    other = plant_file(tmp / "two.toml", hydraulic_toml(axes=2))
    proc = run("--check", tables, "--plant", other)
    assert_refused(proc, "axes")
    (tmp / "junk.lqt").write_bytes(b"junk")
    proc = run("--check", tmp / "junk.lqt")
    assert proc.returncode == 2 and "junk.lqt" in proc.stderr


def test_log_is_replaced_atomically(files):
    tmp, tables, plant = files
    log = tmp / "log.csv"
    log.write_text("old contents\n")
    run_controller(tables, plant, log)
    got = read_log(log)
    assert len(got["t"]) == 50 and np.array_equal(got["tick"], np.arange(50))
    assert sorted(p.name for p in tmp.iterdir()) == ["log.csv", "p.lqt", "plant.toml"]
    # A refused run leaves the old log untouched.
    bad = plant_file(tmp / "bad.toml", "[plant]\nkind = 1\n")
    with pytest.raises(RuntimeFault) as info:
        run_controller(tables, bad, log)
    assert info.value.returncode == 2 and "plant.kind is an integer" in str(info.value)
    assert len(read_log(log)["t"]) == 50


def test_duration_sets_the_tick_count(files):
    tmp, tables, plant = files
    run_controller(tables, plant, tmp / "log.csv", duration=0.123)
    assert len(read_log(tmp / "log.csv")["t"]) == 12  # round(0.123 s * 100 Hz)


def test_runner_reports_missing_log_columns(tmp_path):
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    from lqtrack.errors import InputError
    with pytest.raises(InputError, match=r"x\.csv:1: not an lqtrack run log"):
        read_log(tmp_path / "x.csv")


# ------------------------------------------------------------------ messages as the user meets them

def refused_line(proc: subprocess.CompletedProcess[str]) -> str:
    assert_refused(proc, "")
    return proc.stderr.rstrip("\n")


ARM = '[plant]\nkind = "two_link_arm"\n{plant}\n[controller]\nrate_hz = {rate}\n'


@pytest.mark.parametrize("text,part", [
    # the number as written in the file, not its nearest double printed with 17 digits
    ('[plant]\nkind = "hydraulic"\nzeta = -0.3\n[controller]\nrate_hz = 100.0\n',
     "plant.toml:3: plant.zeta = -0.3, expected a finite number > 0"),
    ('[plant]\nkind = "hydraulic"\nomega_h = [-1e-3]\n[controller]\nrate_hz = 100.0\n',
     "plant.toml:3: plant.omega_h[0] = -1e-3, expected"),
    ('[plant]\nkind = "hydraulic"\n[card]\nnoise_std = -0.1\n[controller]\nrate_hz = 100.0\n',
     "plant.toml:4: card.noise_std = -0.1, expected a finite number >= 0"),
    ('[plant]\nkind = "hydraulic"\naxes = 1_000\n[controller]\nrate_hz = 100.0\n',
     "plant.toml:3: plant.axes = 1_000, expected an integer 1..8"),
    ('[plant]\nkind = "hydraulic"\n[card]\nadc_min = 0.1234567\nadc_max = 0.1\n'
     '[controller]\nrate_hz = 100.0\n',
     "plant.toml:4: card.adc_min[0] = 0.1234567 is not below card.adc_max[0] = 0.1"),
    ('[plant]\nkind = "hydraulic"\n[card]\ndac_min = 0.1234567\n[controller]\nrate_hz = 100.0\n',
     "card.dac_min[0] = 0.1234567, card.dac_max[0] = inf: expected dac_min < dac_max"),
    (ARM.format(plant="l1 = 0.6\nlc1 = 0.7", rate="100.0"),
     "plant.toml:4: plant.lc1 = 0.7, expected <= plant.l1 = 0.6"),
    (ARM.format(plant="", rate="333.3333"),
     "plant.sub_rate = 1000 Hz is not an integer multiple of controller.rate_hz = 333.3333 Hz"),
])
def test_config_messages_echo_numbers_as_written(files, text, part):
    tmp, tables, _ = files
    plant = plant_file(tmp / "plant.toml", text)
    line = refused_line(run("--tables", tables, "--plant", plant, "--log", tmp / "log.csv"))
    assert part in line, line


@pytest.mark.parametrize("flag,value", [
    ("--duration", "1e300"),        # beyond 2^40 ticks
    ("--duration", "0.001"),        # round(0.1 ticks) = 0
    ("--stats-interval", "1e300"),  # was run with a line per tick (the tick count overflowed)
    ("--stats-interval", "0.001"),  # was run with a line per tick
])
def test_seconds_flags_echo_the_text_given(files, flag, value):
    tmp, tables, plant = files
    proc = run("--tables", tables, "--plant", plant, "--log", tmp / "log.csv", flag, value)
    line = refused_line(proc)
    assert f"{flag} '{value}': expected seconds giving 1 to 2^40 ticks at 100 Hz" in line, line
    assert proc.stdout == ""
    assert sorted(p.name for p in tmp.iterdir()) == ["p.lqt", "plant.toml"]


def test_check_errors_carry_the_prefix(files):
    tmp, tables, plant = files
    data = bytearray(tables.read_bytes())
    data[-1] ^= 0xFF
    (tmp / "bad.lqt").write_bytes(bytes(data))
    (tmp / "text.lqt").write_text(hydraulic_toml())
    other = plant_file(tmp / "two.toml", hydraulic_toml(axes=2))
    for argv, part in [
        (["--check", tmp / "missing.lqt"], "missing.lqt: cannot open"),
        (["--check", tmp / "bad.lqt"], "bad.lqt: CRC-32"),
        (["--check", tmp / "text.lqt"], "text.lqt: "),
        (["--check", tmp / "bad.lqt", "--plant", plant], "bad.lqt: CRC-32"),
        (["--check", tables, "--plant", other], "axes"),
    ]:
        proc = run(*argv)
        assert_refused(proc, part)
        assert proc.stdout == "", proc.stdout


def test_error_lines_escape_control_characters(files):
    """A file name with a newline in it still gives one line."""
    tmp, _, _ = files
    proc = run("--check", tmp / "a\nb.lqt")
    assert_refused(proc, "a\\nb.lqt: cannot open")


def _log_refused_before_the_run(tmp, tables, plant, log, part):
    before = sorted(p.name for p in tmp.iterdir())
    # With --stats-interval a run prints a line per 0.1 s: none may appear.
    proc = run("--tables", tables, "--plant", plant, "--log", log, "--stats-interval", "0.1")
    line = refused_line(proc)
    assert f"{log}: " in line and part in line, line
    assert proc.stdout == "", "the run was computed before the log was refused"
    assert sorted(p.name for p in tmp.iterdir()) == before


def test_log_path_is_a_directory(files):
    tmp, tables, plant = files
    (tmp / "logs").mkdir()
    _log_refused_before_the_run(tmp, tables, plant, tmp / "logs", "it is a directory")
    assert list((tmp / "logs").iterdir()) == []


def test_log_path_is_not_a_regular_file(files):
    """The temp file renamed onto a FIFO (or device) would replace it: refused."""
    tmp, tables, plant = files
    os.mkfifo(tmp / "fifo")
    _log_refused_before_the_run(tmp, tables, plant, tmp / "fifo", "not a regular file")
    assert stat.S_ISFIFO((tmp / "fifo").stat().st_mode)


def test_log_parent_missing(files):
    tmp, tables, plant = files
    _log_refused_before_the_run(tmp, tables, plant, tmp / "no" / "log.csv",
                                f"cannot create the log in directory {tmp / 'no'}: No such file")


def test_log_directory_not_writable(files):
    tmp, tables, plant = files
    if os.geteuid() == 0:  # root writes into any mode; sysfs takes no new file from anyone
        _log_refused_before_the_run(tmp, tables, plant, Path("/sys/log.csv"),
                                    "cannot create the log in directory /sys: ")
        assert not Path("/sys/log.csv").exists()
        return
    ro = tmp / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        _log_refused_before_the_run(tmp, tables, plant, ro / "log.csv", "Permission denied")
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


# ------------------------------------------------------------------ outputs that fail, signals

LONG = "1e5"  # s: 10^7 ticks, minutes of work; every run below must stop long before


def long_plant(tmp, faults: str = "", card: str = "") -> Path:
    # A loaded test machine may miss a --realtime deadline: tolerated here, these tests are
    # about outputs and signals (the overrun fault has its own test).
    return plant_file(tmp / "plant.toml", hydraulic_toml(
        controller='at_end = "hold"', faults=faults + "\noverrun_limit = 1000000", card=card))


def leftovers(d: Path) -> list[str]:
    """Temporary files of a log writer (docs/runtime-config.md: .LOG.lqtrack-tmp.PID.N)."""
    return sorted(p.name for p in d.iterdir() if ".lqtrack-tmp." in p.name)


def _file_size_limit(limit: int):
    def setup():
        import resource
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # then write() fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return setup


@pytest.fixture(params=["disk-full", "file-size-limit"])
def small_device(request, tmp_path):
    """A directory where the log's first large write fails: a 64 KiB tmpfs (a full disk,
    ENOSPC; needs root) or RLIMIT_FSIZE (EFBIG, for anyone). Yields (dir, preexec, errno text)."""
    if request.param == "file-size-limit":
        yield tmp_path, _file_size_limit(65536), "File too large"
        return
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root; the file-size-limit case covers the path")
    d = tmp_path / "mnt"
    d.mkdir()
    mount = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)],
                           capture_output=True, text=True, check=False)
    if mount.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mount.stderr.strip()}")
    try:
        yield d, None, "No space left on device"
    finally:
        subprocess.run(["umount", str(d)], check=True)


def test_a_failed_log_write_stops_the_run_with_exit_4(files, small_device):
    tmp, tables, _ = files
    d, preexec, reason = small_device
    plant = long_plant(tmp)
    log = d / "log.csv"
    proc = subprocess.run([EXE, "--tables", tables, "--plant", plant, "--log", log,
                           "--duration", LONG], capture_output=True, text=True, check=False,
                          preexec_fn=preexec, timeout=60)
    assert proc.returncode == 4, proc.stderr
    assert proc.stderr == f"lqtrack-controller: {log}: cannot write the log: {reason}\n"
    assert not log.exists() and leftovers(d) == []


def test_a_fault_before_a_failed_log_write_is_still_reported(files, small_device):
    """The fault line comes last (what `lqtrack run` shows), the exit is 3, not 4."""
    tmp, tables, _ = files
    d, preexec, reason = small_device
    plant = long_plant(tmp, faults='reaction = "zero"\npost_fault_time = 1e5',
                       card='[[card.fault]]\nkind = "nan"\ntick = 5\nchannel = 0\n')
    log = d / "log.csv"
    proc = subprocess.run([EXE, "--tables", tables, "--plant", plant, "--log", log,
                           "--duration", LONG], capture_output=True, text=True, check=False,
                          preexec_fn=preexec, timeout=60)
    assert proc.returncode == 3, proc.stderr
    io_line, fault_line = proc.stderr.splitlines()
    assert io_line == f"lqtrack-controller: {log}: cannot write the log: {reason}"
    assert fault_line.startswith("lqtrack-controller: fault at tick 5 (t = 0.050000 s): sensor")
    assert fault_line.endswith("; reaction: zero")
    assert not log.exists() and leftovers(d) == []


def wait_for(predicate, what: str, timeout: float = 20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = predicate()
        if got:
            return got
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def start_realtime(tables, plant, log, duration: str = "60"):
    """A paced run (60 s by default); returns once its temp log exists (the run is under way)."""
    proc = subprocess.Popen([EXE, "--tables", tables, "--plant", plant, "--log", log,
                             "--realtime", "--duration", duration],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: leftovers(Path(log).parent), "the run's temp log")
    return proc


def test_log_directory_removed_under_the_run(files):
    tmp, tables, _ = files
    d = tmp / "logs"
    d.mkdir()
    plant = long_plant(tmp)
    proc = start_realtime(tables, plant, d / "log.csv", "0.5")
    shutil.rmtree(d)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 4, err
    assert err.splitlines()[-1] == (f"lqtrack-controller: {d / 'log.csv'}: cannot write the "
                                    "log: No such file or directory")


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGHUP"])
def test_signal_ends_the_run_with_a_truncated_log(files, sig):
    tmp, tables, _ = files
    number = int(getattr(signal, sig))
    log = tmp / "log.csv"
    proc = start_realtime(tables, long_plant(tmp), log)
    time.sleep(0.2)  # paced at 100 Hz: about 20 ticks
    proc.send_signal(number)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + number, err
    got = read_log(log)
    ticks = len(got["tick"])
    assert 0 < ticks < 6000 and np.array_equal(got["tick"], np.arange(ticks))
    assert got.truncated == f"{sig} (signal {number}) after {ticks} ticks"
    assert log.read_text().endswith(f"\n# truncated: {got.truncated}\n")
    assert err.splitlines()[-1] == (f"lqtrack-controller: stopped by {sig} after {ticks} ticks; "
                                    f"the log {log} ends with '# truncated'")
    assert leftovers(tmp) == []


def test_after_sigkill_the_next_run_removes_the_stale_temp_log(files):
    tmp, tables, _ = files
    plant = long_plant(tmp)
    log = tmp / "log.csv"
    proc = start_realtime(tables, plant, log)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    stale = leftovers(tmp)
    assert stale == [f".log.csv.lqtrack-tmp.{proc.pid}.0"]
    live = tmp / f".log.csv.lqtrack-tmp.{os.getpid()}.0"  # this test's pid: alive
    live.write_text("not ours to remove\n")
    other = tmp / f".other.csv.lqtrack-tmp.{proc.pid}.0"   # another output's: not this run's
    other.write_text("x\n")
    run_controller(tables, plant, log)
    assert leftovers(tmp) == sorted([live.name, other.name])
    assert len(read_log(log)["t"]) == 50 and read_log(log).truncated is None


@pytest.mark.parametrize("argv", [["--check", "{t}"], ["--check", "{t}", "--plant", "{p}"],
                                  ["--help"]])
def test_stdout_full_or_closed_is_an_io_error(files, argv):
    _, tables, plant = files
    args = [a.format(t=tables, p=plant) for a in argv]
    with open("/dev/full", "w") as full:
        proc = subprocess.run([EXE, *args], stdout=full, stderr=subprocess.PIPE, text=True,
                              check=False)
    assert proc.returncode == 4
    assert proc.stderr == "lqtrack-controller: cannot write to stdout: No space left on device\n"
    closed = subprocess.run(f'"{EXE}" {" ".join(args)} >&-', shell=True, capture_output=True,
                            text=True, check=False)
    assert closed.returncode == 4
    assert closed.stderr == "lqtrack-controller: cannot write to stdout: it is closed\n"


def test_stats_to_a_full_or_closed_stdout_is_an_io_error(files):
    tmp, tables, plant = files
    log = tmp / "log.csv"
    run = [EXE, "--tables", str(tables), "--plant", str(plant), "--duration", LONG,
           "--stats-interval", "0.01"]
    with open("/dev/full", "w") as full:
        proc = subprocess.run([*run, "--log", log], stdout=full, stderr=subprocess.PIPE,
                              text=True, check=False, timeout=60)
    assert proc.returncode == 4
    assert proc.stderr == ("lqtrack-controller: cannot write the statistics to stdout: "
                           "No space left on device\n")
    assert not log.exists() and leftovers(tmp) == []
    closed = subprocess.run(" ".join(f'"{a}"' for a in run) + " >&-", shell=True,
                            capture_output=True, text=True, check=False, timeout=60)
    assert closed.returncode == 4
    assert closed.stderr == ("lqtrack-controller: --stats-interval: cannot write the statistics "
                             "to stdout: it is closed\n")


def test_overrun_fault_names_its_key(files):
    tmp, tables, _ = files
    plant = plant_file(tmp / "plant.toml", hydraulic_toml(
        card="[[card.stall]]\ntick = 10\nseconds = 0.05\n", faults="post_fault_time = 0.05"))
    with pytest.raises(RuntimeFault) as info:
        run_controller(tables, plant, tmp / "log.csv", realtime=True)
    assert info.value.returncode == 3
    assert str(info.value).endswith(f"; faults.overrun_limit = 0 in {plant} sets the missed "
                                    "deadlines tolerated")
