"""``mpc-muscle compare --error-scale {load,all,panel}``: the report's error panels' scale.

Provenance: issue 26 item 6 gave ``compare(error_scale=)`` a shared scale option for the
report's error panels, but the CLI had no flag for it (``--error-scale``: unrecognized).
"""

from __future__ import annotations

import html

import pytest

from mpc_muscle.cli import main
from mpc_muscle.report_figures import ERROR_SCALES

#: how the error panels' caption in report.html names each scale
CAPTION = {"load": "all panels of this load share one scale",
           "all": "all panels of every load share one scale",
           "panel": "each panel has its own scale"}


@pytest.mark.parametrize("scale", [None, "all", "panel"])
def test_compare_error_scale_reaches_the_report(tmp_path, capsys, scale):
    flag = [] if scale is None else ["--error-scale", scale]
    assert main(["compare", "--duration", "2", "--controllers", "PI", "--out", str(tmp_path),
                 "-q", *flag]) == 0, capsys.readouterr().err
    page = (tmp_path / "report.html").read_text()
    assert set(CAPTION) == set(ERROR_SCALES)
    for name in ERROR_SCALES:   # the error panels' caption says which scale they use
        said = html.escape(CAPTION[name]) in page
        assert said == (name == (scale or "load")), name


def test_compare_error_scale_refuses_another_value(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--error-scale", "loads", "--no-output"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--error-scale" in err
    assert "'load', 'all', 'panel'" in err
