"""The clutter chart draws VGN's criterion beside graspq's when the report has it, and reads older reports."""

from __future__ import annotations

from models.benchmark.clutter_plots import plot_clutter


def _policy(gsr: float, vgn: float | None) -> dict:
    out = {"gsr": gsr, "gsr_ci": [gsr - 0.1, gsr + 0.1], "dr": 0.5, "dr_ci": [0.4, 0.6]}
    if vgn is not None:
        out |= {"gsr_vgn": vgn, "gsr_vgn_ci": [vgn - 0.05, min(1.0, vgn + 0.05)]}
    return out


def test_the_chart_has_a_vgn_bar_only_when_every_policy_has_the_figure(tmp_path):
    png = tmp_path / "a.png"
    drawn = plot_clutter({"vae": _policy(0.7, 0.85), "random": _policy(0.5, 0.8)}, png, scene="bin", rounds=20)
    assert drawn == ("gsr", "gsr_vgn", "dr") and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a report written before the VGN column (or one policy without it): the two bars it always had
    assert plot_clutter({"vae": _policy(0.7, None)}, tmp_path / "b.png", scene="pile") == ("gsr", "dr")
    assert plot_clutter({"vae": _policy(0.7, 0.9), "oracle": _policy(0.8, None)}, tmp_path / "c.png",
                        scene="pile") == ("gsr", "dr")
    # a policy without a figure (None) still draws
    none = _policy(0.7, 0.9) | {"gsr": None, "gsr_ci": [None, None]}
    assert plot_clutter({"vae": none}, tmp_path / "d.png", scene="packed") == ("gsr", "gsr_vgn", "dr")
