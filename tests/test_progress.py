"""The progress bar's total may grow on the way (a refined table announces each round)."""

import io

from granflow.progress import Progress


def test_a_total_announced_in_rounds_keeps_the_log_lines_coming():
    out = io.StringIO()  # not a terminal: a line every 10 %
    bar = Progress(None, "table", "slips", stream=out)
    bar.extend(10)
    bar.advance(5)
    assert bar.total == 10 and "50.0% 5/10" in out.getvalue()
    bar.extend(10)  # a refinement: the share done falls to 25 %
    bar.advance(10)
    assert bar.total == 20 and "75.0% 15/20" in out.getvalue()
    bar.advance(5)
    bar.close()
    assert out.getvalue().count("100.0% 20/20") >= 1
