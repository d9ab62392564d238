"""The learning curve: the update whose candidate was kept is marked, the legend is off the data."""

from types import SimpleNamespace

from csched.trainer import training_log
from csched.trainer.training_log import TrainingLog


def test_the_kept_update_is_marked_on_the_curve(tmp_path, monkeypatch):
    drawn = {}
    real = training_log.plot_learning_curve

    def spy(rows, x_key, curve_keys, path, title, kept=None):
        drawn["kept"] = kept
        return real(rows, x_key, curve_keys, path, title, kept)

    monkeypatch.setattr(training_log, "plot_learning_curve", spy)
    trainer = SimpleNamespace(log_fields=("generation", "score"), x_key="generation",
                              curve_keys=("score",), algorithm="cem", seed=0,
                              keeper=SimpleNamespace(best={"generation": 2}))  # fmt: skip
    png = tmp_path / "curve.png"
    log = TrainingLog(tmp_path / "log.csv", png)
    log.on_start(trainer)
    for g, score in ((1, 0.1), (2, 0.9), (3, 0.4)):
        log.on_update(trainer, {"generation": g, "score": score})
    log.on_end(trainer)
    assert drawn["kept"] == 2 and png.read_bytes().startswith(b"\x89PNG")


def test_the_legend_sits_below_the_axes(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = []
    monkeypatch.setattr(plt, "close", figures.append)  # keep the figure to look at it
    rows = [{"generation": g, "score": s, "difficulty": 0.5} for g, s in ((1, 0.2), (2, 0.8))]
    training_log.plot_learning_curve(rows, "generation", ["score"], tmp_path / "c.png", "t", 2)
    (fig,) = figures
    (legend,) = fig.legends
    texts = [t.get_text() for t in legend.get_texts()]
    assert texts == ["score", "kept: generation 2", "difficulty"]
    fig.canvas.draw()
    axes_bottom = fig.axes[0].get_window_extent().y0
    assert legend.get_window_extent().y1 <= axes_bottom + 1
    assert fig.axes[0].get_legend() is None
