"""Figures that render whole: nothing clipped, axes that read in their units."""

from __future__ import annotations

from wipcart.experiments.benchmark import plots


def test_the_learning_curve_keeps_its_title_inside_and_its_y_axis_in_metres():
    # RMS values that differ in the fourth digit around 3 m: matplotlib's default would
    # print the axis as an offset ("+3.12") from ticks like 0.0001.
    rows = [
        {"timesteps": str(t), "rms_tracking_error_m": str(3.1201 + 1e-5 * k), "falls": str(k % 2)}
        for k, t in enumerate((0, 2048, 4096, 6144))
    ]
    manifest = {"action_repeat": 5, "config": {"eval_episodes": 4}}
    fig = plots.learning_curve_figure(rows, manifest, "residual")
    ax = fig.axes[0]
    fig.tight_layout()  # as save_figure does
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    title, frame = ax.title.get_window_extent(renderer), fig.bbox
    assert frame.x0 <= title.x0 and title.x1 <= frame.x1 and title.y1 <= frame.y1
    assert ax.yaxis.get_offset_text().get_text() == ""
    assert all(float(t.get_text().replace("−", "-")) > 3.1 for t in ax.get_yticklabels())
    plots.plt.close(fig)
