"""Progress reporting: a bar on a terminal, timed plain lines in a log, never 'nan'."""

import io

from dwknn_mj.progress import Progress


class FakeTTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_log_lines_at_the_interval_and_at_the_end_without_nan():
    out = io.StringIO()
    p = Progress("kinematic N=50", stream=out, interval=3600.0)
    for done in range(0, 2001):
        p(done, 2000)
    lines = out.getvalue().splitlines()
    # The first call and the last write a line; the hour-long interval suppresses the rest.
    assert len(lines) == 2, lines
    assert lines[0].startswith("kinematic N=50: 0/2000 steps (0 %)") and "? left" in lines[0]
    assert lines[1].startswith("kinematic N=50: 2000/2000 steps (100 %)")
    assert "nan" not in out.getvalue().lower() and "\r" not in out.getvalue()


def test_every_call_writes_a_line_at_interval_zero_and_nothing_after_the_end():
    out = io.StringIO()
    p = Progress("sweep", stream=out, interval=0.0, unit="runs")
    for done in (1, 2, 3, 3):
        p(done, 3)
    assert [ln.split(" (")[0] for ln in out.getvalue().splitlines()] == \
        ["sweep: 1/3 runs", "sweep: 2/3 runs", "sweep: 3/3 runs"]


def test_terminal_gets_a_redrawn_bar_and_quiet_gets_nothing():
    tty = FakeTTY()
    p = Progress("render", stream=tty)
    for done in range(11):
        p(done, 10)
    assert "\r" in tty.getvalue() and "10/10" in tty.getvalue()
    silent = io.StringIO()
    q = Progress("render", enabled=False, stream=silent, interval=0.0)
    q(5, 10)
    q(10, 10)
    assert silent.getvalue() == ""


def test_remaining_time_is_measured_from_the_first_unit_not_the_set_up():
    p = Progress("render", stream=io.StringIO(), interval=0.0, unit="frames")
    first = p.format_line(1, 100, elapsed=50.0)  # 50 s of set-up before the first frame
    later = p.format_line(11, 100, elapsed=51.0)  # then 10 frames in 1 s: 89 left, 8.9 s
    assert first.endswith("? left")
    assert later == "render: 11/100 frames (11 %), 00:51 elapsed, 00:08 left"
