"""The mirrored-dip and gravity checks and the recorded-axes check name one fix. A recording whose magnetometer z is
mirrored against its accelerometer (BROAD trial 03, mz negated, without its gyro, which would refuse it at
calibrate), calibrated as it stands, then read at its site: the dip check said "pass --axes frd --accel-axes flu",
which the calibration's recorded axes refused with "pass --axes flu --accel-axes flu", which the dip check refused
again. Now, where a calibration is in use, the fix is the recalibration command with the new mapping, then that
mapping here; and the refusal of a mapping other than the fitted one names that recalibration as its other fix.

Each test follows the printed fix literally (``_follow``: the options and the calibrate command are parsed from
the message and run) and must end in success within two steps."""

from __future__ import annotations

import re
import shlex
import shutil
import warnings

import numpy as np
import pytest
from _support.shared_data import shared_data

from compasscal.cli.main import main

SITE = ["--lat", "52.51", "--lon", "13.32", "--date", "2021-06-01"]   # Berlin (BROAD), IGRF inclination +68 deg
#: the recalibration both messages print: the calibrate command and its -o (the rest of the user's options kept)
RECALIBRATE = re.compile(r"compasscal calibrate (.+?) -o (\S+) \(your other options as before\)")
#: the fix that changes the options only
PASS = re.compile(r"pass (--axes \S+ --accel-axes \S+)")
MAPPING = ("--axes", "--accel-axes", "--accel-sign", "--cal")


def _table(tmp_path, name: str, negate_mz: bool):
    """broad_03 (IMU axes flu) without its gyro columns, its mz negated where ``negate_mz``."""
    src = shared_data("real/broad/broad_03_undisturbed_slow_rotation_C.csv")
    data = np.genfromtxt(src, delimiter=",", names=True)
    cols = ["t", "mx", "my", "mz", "ax", "ay", "az"]
    rows = np.column_stack([data[c] for c in cols])
    if negate_mz:
        rows[:, 3] = -rows[:, 3]
    path = tmp_path / name
    np.savetxt(path, rows, delimiter=",", header=",".join(cols), comments="", fmt="%.7g")
    return path


def _run(argv, capsys) -> tuple[int, list[str]]:
    """Exit code and the lines that are an error or a warning (heading's summary on standard output has its own)."""
    capsys.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = main(argv)
    printed = capsys.readouterr()
    err = printed.err.splitlines() + printed.out.splitlines()
    return code, [line for line in err if ": error: " in line or "warning: " in line] + \
        [str(w.message) for w in caught]


def _replace(argv: list[str], options: list[str]) -> list[str]:
    """``argv`` with the mapping options (and --cal) in ``options`` replacing its own."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in MAPPING:
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out + options


def _follow(argv, calibrate_rest, capsys, prefer="first") -> tuple[int, list[str]]:
    """Run ``argv`` and follow the fix its error (or a warning that names one) prints, literally, until it
    succeeds without advice: a recalibration (``compasscal calibrate ... -o CAL``, run with ``calibrate_rest``, the
    user's other calibrate options, then the same mapping and ``--cal CAL`` here) or options to pass. ``prefer``:
    which fix of a message naming two ("first", as printed, or "recalibrate"). Returns the steps taken and the
    messages followed."""
    followed: list[str] = []
    for step in range(3):
        code, lines = _run(argv, capsys)
        advice = [line for line in lines if RECALIBRATE.search(line) or PASS.search(line)]
        if code == 0 and not advice:
            return step, followed
        assert advice, (code, lines)
        line = advice[0]
        followed.append(line)
        recal, passed = RECALIBRATE.search(line), PASS.search(line)
        if recal and (prefer == "recalibrate" or not passed or recal.start() < passed.start()):
            command, cal = shlex.split(recal.group(1)), recal.group(2)
            assert main(["calibrate", *command, *calibrate_rest, "-q", "-o", cal]) == 0, line
            argv = _replace(argv, [*command[1:], "--cal", cal])   # command[0]: the recording
        else:
            argv = _replace(argv, [*shlex.split(passed.group(1)), "--cal", argv[argv.index("--cal") + 1]])
    raise AssertionError(f"no success within two steps: {followed}")


@pytest.fixture(scope="module")
def mirrored(tmp_path_factory):
    """The mz-negated table and its calibration as it stands (--axes flu, as BROAD's IMU is read)."""
    out = tmp_path_factory.mktemp("mirror")
    table = _table(out, "m.csv", negate_mz=True)
    cal = out / "m.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["calibrate", str(table), "--axes", "flu", "--units", "uT", "-q", "-o", str(cal)]) == 0
    return table, cal, out


def _own_copy(mirrored, tmp_path):
    """The table and a copy of its calibration in ``tmp_path`` (a fix followed may rewrite the calibration)."""
    table, cal, _ = mirrored
    copy = tmp_path / cal.name
    shutil.copy(cal, copy)
    return table, copy, tmp_path


def _heading(table, cal, out, *options):
    return ["heading", str(table), "--cal", str(cal), "--units", "uT", *SITE, "-o", str(out / "h.csv"), *options]


def test_the_dip_check_names_the_recalibration_and_following_it_succeeds(mirrored, tmp_path, capsys, monkeypatch):
    table, cal, out = _own_copy(mirrored, tmp_path)
    monkeypatch.chdir(out)
    steps, followed = _follow(_heading(table, cal, out, "--axes", "flu"), ["--units", "uT"], capsys)
    assert steps == 1, followed
    assert "opposite sign of the site's model inclination" in followed[0]
    # a mirror (the full-accel fit's rotation takes up any turn): the z column negated, the accelerometer as read
    assert "compasscal calibrate" in followed[0] and "--axes 'fld!' --accel-axes flu" in followed[0]
    # the accelerometer reads -9.8 level as specific force does: its sign is not offered (it would lead back)
    assert "--accel-sign" not in followed[0] and "the accelerometer's sign is right" in followed[0]


@pytest.mark.parametrize("prefer", ["first", "recalibrate"])
def test_the_old_advice_refused_by_the_recorded_axes_leads_to_the_same_fix(mirrored, tmp_path, capsys, monkeypatch,
                                                                            prefer):
    """The rotated mapping the dip check used to advise, passed with the old calibration: refused. Its first fix
    (the fitted mapping) meets the dip check, whose recalibration succeeds; its other fix (recalibrate with the
    mapping given, into the calibration given) fits the mirror again, which the dip check names, and its fix
    succeeds: two steps either way, never back to the refusal."""
    table, cal, out = _own_copy(mirrored, tmp_path)
    monkeypatch.chdir(tmp_path)
    argv = _heading(table, cal, tmp_path, "--axes", "frd", "--accel-axes", "flu")
    steps, followed = _follow(argv, ["--units", "uT"], capsys, prefer=prefer)
    assert "the calibration was fitted to readings mapped with --axes flu --accel-axes flu" in followed[0]
    assert f"-o {cal}" in followed[0]   # the recalibration writes the calibration given
    assert steps == 2, followed
    # the mirror is the fitted mapping's z column negated: flu's fld!, and refitted to frd, fru! (flu and frd differ by
    # a turn, which the fit takes up)
    assert "opposite sign of the site's model inclination" in followed[1]
    assert ("'fld!'" if prefer == "first" else "'fru!'") in followed[1]


def test_apply_refusal_names_the_recalibration(mirrored, tmp_path, capsys, monkeypatch):
    table, cal, out = _own_copy(mirrored, tmp_path)
    monkeypatch.chdir(out)
    code, lines = _run(["apply", str(cal), str(table), "--units", "uT", "--axes", "fld!", "--accel-axes", "flu",
                        "-o", str(out / "a.csv")], capsys)
    assert code == 2 and len(lines) >= 1
    fix = RECALIBRATE.search(lines[0])
    assert fix and fix.group(2) == str(cal) and "--axes 'fld!' --accel-axes flu" in fix.group(1), lines[0]
    fixed = out / "fixed.json"
    assert main(["calibrate", *shlex.split(fix.group(1)), "--units", "uT", "-q", "-o", str(fixed)]) == 0
    assert main(["apply", str(fixed), str(table), "--units", "uT", "--axes", "fld!", "--accel-axes", "flu", "-q",
                 "-o", str(out / "a.csv")]) == 0


def test_the_gravity_check_names_the_recalibration_and_following_it_succeeds(tmp_path, capsys, monkeypatch):
    """The accelerometer read with the wrong axes (frd for BROAD's flu IMU) and calibrated so: heading warned "pass
    --accel-axes flu", which the recorded axes refused; the warning now names the recalibration, which ends it."""
    monkeypatch.chdir(tmp_path)
    table, cal = _table(tmp_path, "g.csv", negate_mz=False), tmp_path / "g.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["calibrate", str(table), "--axes", "flu", "--accel-axes", "frd", "--units", "uT", "-q",
                     "-o", str(cal)]) == 0
    argv = _heading(table, cal, tmp_path, "--axes", "flu", "--accel-axes", "frd")
    steps, followed = _follow(argv, ["--units", "uT"], capsys)
    assert steps == 1 and "reads z = +9.8" in followed[0], followed
    assert "--axes flu --accel-axes flu" in followed[0]
