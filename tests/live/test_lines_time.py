"""Text lines with a time column are timed as the same CSV file is (the CSV reader's column rule and unit); without
one the stream is untimed and says so once (a referee: live --source stdin < broad_03 ended at sphere 1.78 deg where
calibrate and live --source replay gave full-accel 1.5, the lines' t never read)."""

from __future__ import annotations

import numpy as np

from _support.shared_data import shared_data
from compasscal.io import read_recording
from compasscal.live import LiveOptions, LiveSession
from compasscal.live.lines import (NO_TIME, UNTIMED_COST_GYRO, UNTIMED_COST_NO_GYRO, UNTIMED_FROM_NOW,
                                   UNTIMED_FROM_NOW_GYRO, LineParser, untimed_note)
from compasscal.live.sources import ReplaySource, StdinSource


def _parsed(lines: list[str], **options) -> tuple[LineParser, np.ndarray | None]:
    p = LineParser(units="uT", **options)
    return p, p.seconds(p.parse(lines).t_s)


def test_the_time_column_is_read_in_the_unit_its_name_says():
    p, t = _parsed(["timestamp_us,mx,my,mz"] + [f"{1000 + 20000 * k},1,2,{k}" for k in range(30)])
    np.testing.assert_allclose(t, 0.001 + 0.02 * np.arange(30), rtol=1e-12)
    assert not p.notes, p.notes


def test_a_unit_inferred_from_the_spacing_is_said_as_the_csv_reader_warns_it():
    p, t = _parsed(["time,mx,my,mz"] + [f"{20 * k},1,2,{k}" for k in range(30)])   # ms: 50 Hz, not 0.05 Hz
    np.testing.assert_allclose(t, 0.02 * np.arange(30), rtol=1e-12)
    assert len(p.notes) == 1 and "column 'time' read as milliseconds" in p.notes[0]


def test_lines_without_time_are_untimed_said_once():
    p = LineParser(units="uT")
    for _ in range(2):
        assert p.seconds(p.parse(["mx,my,mz", "1,2,3", "4,5,6"]).t_s) is None
        assert p.seconds(p.parse(["1,2,3", "mx=1 my=2 mz=3"]).t_s) is None
    assert p.notes == [untimed_note(["header"], gyro=False)]   # (the kinds seen when it was first said)
    p = LineParser(units="uT")
    assert p.seconds(p.parse(["mx,my,mz", "1,2,3", "4,5,6", "1,2,3", "mx=1 my=2 mz=3"]).t_s) is None
    assert all(NO_TIME[k] in p.notes[0] for k in ("header", "key=value")), p.notes
    p = LineParser(units="uT")   # a time column, but no stamp in it: not "no time column"
    assert p.seconds(p.parse(["t,mx,my,mz", ",1,2,3", "nan,4,5,6"]).t_s) is None
    assert p.notes == [untimed_note(["empty"], gyro=False)]


def test_the_untimed_note_says_what_time_costs_for_the_stream_s_columns():
    """A magnetometer-only stream has no gyro to lag behind (a referee: its untimed note spoke of the lag behind the
    gyro and of the gyro's criteria); with a gyro, the lag is what is lost."""
    mag_only = LineParser(units="uT")
    assert mag_only.seconds(mag_only.parse(["1,2,3", "4,5,6"]).t_s) is None
    assert len(mag_only.notes) == 1 and "gyro's criteria" not in mag_only.notes[0]
    assert UNTIMED_COST_NO_GYRO in mag_only.notes[0] and "lag behind the gyro" not in mag_only.notes[0]
    with_gyro = LineParser(units="uT", accel_units="mps2")
    assert with_gyro.seconds(with_gyro.parse(["1,2,3,0,0,-9.8,0.1,0,0"] * 3).t_s) is None
    assert len(with_gyro.notes) == 1 and UNTIMED_COST_GYRO in with_gyro.notes[0]


def test_motioncal_lines_are_untimed_said_as_motioncal_s():
    """MotionCal's Raw: lines hold exactly nine int16 values (its serialdata.c refuses any other count), no time nor
    counter: the note names that format, not a CSV header the user never sent, and the lag it costs (a gyro)."""
    p = LineParser()
    assert p.seconds(p.parse(["Raw:0,0,8192,16,0,-32,250,-100,400"] * 3).t_s) is None
    assert p.notes == [untimed_note(["motioncal"], gyro=True)]
    assert NO_TIME["motioncal"] in p.notes[0] and "CSV header names" not in p.notes[0]
    assert UNTIMED_COST_GYRO in p.notes[0]


def test_key_value_lines_with_a_time_key_are_timed_as_a_csv_column():
    """``t_us=... mx=...``: the key is the time column, in the unit its name says (a CSV header's rule); without
    it (before) every row was untimed."""
    p, t = _parsed([f"t_us={1000 + 20000 * k} mx=1 my=2 mz={k}" for k in range(30)])
    np.testing.assert_allclose(t, 0.001 + 0.02 * np.arange(30), rtol=1e-12)
    assert not p.notes, p.notes
    p, t = _parsed([f"time={20 * k} mx=1 my=2 mz={k}" for k in range(30)])   # ms, inferred as a file's is
    np.testing.assert_allclose(t, 0.02 * np.arange(30), rtol=1e-12)
    assert len(p.notes) == 1 and "column 'time' read as milliseconds" in p.notes[0]


def test_a_key_value_line_with_another_time_key_makes_the_stream_untimed():
    p = LineParser(units="uT")
    first = p.parse([f"t={0.01 * k:.2f} mx=1 my=2 mz={k}" for k in range(10)]).t_s
    assert p.seconds(first) is not None
    later = p.parse([f"time={0.1 + 0.01 * k:.2f} mx=1 my=2 mz={k}" for k in range(10)]).t_s
    assert p.seconds(np.concatenate([first, later])) is None
    assert p.notes == [f"a later key names the time column 'time', not 't': {UNTIMED_FROM_NOW}"]


def test_time_going_backwards_makes_the_stream_untimed_for_good_said_once():
    """A stamp below the one before: the whole stream untimed from then on (t_s None, every row kept), not NaN
    stamps, which the cleaning drops as rows without a time (a reviewer's stream went from good to refused)."""
    lines = ["t,mx,my,mz"] + [f"{0.01 * k:.2f},1,2,{k}" for k in range(10)] + ["0.05,1,2,3", "0.11,1,2,3"]
    p = LineParser(units="uT")
    timed = p.seconds(p.parse(lines[:11]).t_s)
    assert timed is not None
    np.testing.assert_allclose(timed, 0.01 * np.arange(10))
    samples = p.parse(lines[11:])
    assert p.seconds(np.concatenate([timed, samples.t_s])) is None
    assert p.seconds(p.parse(["0.12,1,2,3"]).t_s) is None   # the later rows are in order, the stream stays untimed
    assert len(p.notes) == 1 and "time goes backwards at input line 12 (t 0.09, then 0.05" in p.notes[0]
    assert UNTIMED_FROM_NOW in p.notes[0]


def test_time_going_backwards_names_the_input_line_not_the_kept_sample():
    """Comment, blank and malformed lines, a second header and MotionCal lines keep no sample: the note names the
    line of the stream the user can find (before: the kept sample's number + 2, row 12 here for input line 19)."""
    lines = (["# device v1.2", "t,mx,my,mz", ""] + [f"{0.01 * k:.2f},1,2,{k}" for k in range(5)]
             + ["garbage", "# again", "t,mx,my,mz", "Raw:0,0,8192,16,0,-32,250,-100,400"]
             + [f"{0.05 + 0.01 * k:.2f},1,2,{k}" for k in range(5)] + ["", "0.02,1,2,3"])
    assert lines[18] == "0.02,1,2,3"
    p = LineParser(units="uT")
    half = p.parse(lines[:9])
    samples = p.parse(lines[9:])
    assert p.seconds(np.concatenate([half.t_s, samples.t_s])) is None
    assert len(p.notes) == 1 and "time goes backwards at input line 19 (t 0.09, then 0.02" in p.notes[0], p.notes
    assert p.notes[0].endswith(UNTIMED_FROM_NOW + UNTIMED_FROM_NOW_GYRO)   # the MotionCal line had a gyro


def test_time_going_backwards_speaks_of_the_gyro_only_where_the_stream_has_one():
    for header, cells, gyro in (("t,mx,my,mz", "1,2,3", False),
                                ("t,mx,my,mz,ax,ay,az,gx,gy,gz", "1,2,3,0,0,-9.8,0,0,0", True)):
        p = LineParser(units="uT", accel_units="mps2")
        p.parse([header, f"0.1,{cells}", f"0.2,{cells}", f"0.15,{cells}"])
        assert len(p.notes) == 1 and p.notes[0].endswith(UNTIMED_FROM_NOW + (UNTIMED_FROM_NOW_GYRO if gyro else ""))
        assert ("gyro" in p.notes[0]) == gyro, p.notes


def test_a_reset_session_compares_the_stamps_after_it_only(tmp_path):
    """Reset forgets every row: a stream whose stamps restart after it (the device restarted too) stays timed."""
    options = LiveOptions(refit_worker=False)
    session = LiveSession(lambda sink: StdinSource(sink, LineParser(units="uT"), stream=None), options)
    session.source.feed("".join(["t,mx,my,mz\n"] + [f"{1 + 0.01 * k:.2f},1,2,{k}\n" for k in range(20)]).encode())
    session.reset()
    session.source.feed("".join(f"{0.01 * k:.2f},1,2,{k}\n" for k in range(20)).encode())
    rec = session.recording()
    assert rec.t_s is not None and len(rec) == 20 and not session.source.parser.notes


def test_a_later_header_with_another_time_column_makes_the_stream_untimed():
    p = LineParser(units="uT")
    first = p.parse(["t,mx,my,mz"] + [f"{0.01 * k:.2f},1,2,{k}" for k in range(10)]).t_s
    assert p.seconds(first) is not None
    later = p.parse(["time,mx,my,mz"] + [f"{0.1 + 0.01 * k:.2f},1,2,{k}" for k in range(10)]).t_s
    assert p.seconds(np.concatenate([first, later])) is None and p.seconds(first) is None
    assert p.notes == [f"a later header names the time column 'time', not 't': {UNTIMED_FROM_NOW}"]


def test_stdin_lines_going_back_in_time_keep_every_row(tmp_path):
    """Tuning recording broad_03's lines with t restarting at row 101 (a reviewer: good before, refused when the
    stamps from there were NaN): every row reaches the refit, untimed."""
    path = shared_data("real/broad/broad_03_undisturbed_slow_rotation_C.csv")
    lines = path.read_text().splitlines()
    cells = lines[101].split(",")
    lines[101] = ",".join(["0.0001"] + cells[1:])
    back = tmp_path / "back.csv"
    back.write_text("\n".join(lines) + "\n")
    options = LiveOptions(refit_worker=False, mag_axes="flu")
    with open(back, "rb") as stream:
        session = LiveSession(lambda sink: StdinSource(sink, LineParser(units="uT"), stream=stream), options)
        session.source.run()
    rec = session.recording()
    assert rec.t_s is None and len(rec) == len(lines) - 1
    cal = session.refit().run.calibration
    dropped = cal.quality.get("dropped", {})
    assert "no_time" not in dropped and cal.quality["mag_lag_s"] is None
    assert cal.quality["n_samples"] == len(rec) - sum(dropped.values())


def test_stdin_lines_with_t_give_the_replay_s_calibration(tmp_path):
    """Tuning recording broad_03 (--axes flu): its lines on stdin are calibrated as its replay is (full-accel, the
    lag compensated), the same rows with the same time stamps."""
    path = shared_data("real/broad/broad_03_undisturbed_slow_rotation_C.csv")
    options = LiveOptions(refit_worker=False, mag_axes="flu")
    replay = LiveSession(lambda sink: ReplaySource(sink, read_recording(path, units="uT"), speed=1e9), options)
    replay.source.run()
    with open(path, "rb") as stream:
        lines = LiveSession(lambda sink: StdinSource(sink, LineParser(units="uT"), stream=stream), options)
        lines.source.run()
    a, b = replay.recording(), lines.recording()
    np.testing.assert_array_equal(a.t_s, b.t_s)
    np.testing.assert_array_equal(a.mag, b.mag)
    cal_a, cal_b = replay.refit().run.calibration, lines.refit().run.calibration
    assert cal_b.model == cal_a.model == "full-accel"
    assert cal_b.quality["mag_lag_s"] is not None
    np.testing.assert_allclose(cal_b.offset, cal_a.offset, rtol=0, atol=1e-9 * cal_a.field_strength)
    np.testing.assert_allclose(cal_b.matrix, cal_a.matrix, rtol=0, atol=1e-9)
    assert not [n for n in lines.source.parser.notes if "carry no time stamps" in n]
