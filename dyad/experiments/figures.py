"""The report's PNG figures: the paper's Figure 2, duration histograms, one dialog's timeline.

Each figure has a data function (``bellman_curve_data``, ``duration_histogram_data``; the
timeline's data is the pipeline's timeline dict), a ``draw_*`` function returning the
matplotlib figure (its artists carry ``gid`` labels: ``<algorithm>:test``, ``reward``,
``track:<row>:<action>``, ...) and a ``*_figure`` function that writes the PNG.

All figures are drawn with matplotlib's non-interactive Agg backend (no display needed) and
written atomically (temp file, then ``os.replace``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dyad.atomic import atomic_path
from dyad.experiments.results import HUMAN, RunResults
from dyad.experiments.tables import display

#: The paper's ablation, in the order Figure 2 introduces its parts.
ABLATION = ("nfq", "dqn", "batch_dqn")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    path = Path(path)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=120, bbox_inches="tight")
    finally:
        _pyplot().close(fig)
    return path


def bellman_curve_data(results: RunResults, *, fold: int | None = None,
                       algorithms: Sequence[str] = ABLATION) -> tuple[int | None, dict[str, dict[str, tuple[list[float], list[float]]]]]:
    """What Figure 2 plots: per algorithm, ``{"test": (epochs, residuals), "train": (...)}`` on one fold.

    Args:
        results: the run's results (``FoldResult.history`` rows with ``epoch`` and
            ``test_bellman_residual`` / ``train_bellman_residual``).
        fold: which fold; default the lowest fold every algorithm with a history has.
        algorithms: legend order; other trained algorithms with a history follow.

    Returns:
        ``(fold, curves)``; ``(None, {})`` when no algorithm has a training history.
    """
    present = [a for a in results.algorithms() if any(f.history for f in results.of(a))]
    order = [a for a in algorithms if a in present] + [a for a in present if a not in algorithms]
    if not order:
        return None, {}
    if fold is None:
        common = set.intersection(*({f.fold for f in results.of(a) if f.history} for a in order))
        fold = min(common) if common else min(f.fold for f in results.of(order[0]) if f.history)
    curves: dict[str, dict[str, tuple[list[float], list[float]]]] = {}
    for algo in order:
        rows = next((f.history for f in results.of(algo) if f.fold == fold and f.history), None)
        if not rows:
            continue
        for key, part in (("test_bellman_residual", "test"), ("train_bellman_residual", "train")):
            pts = [(float(r["epoch"]), float(r[key])) for r in rows
                   if key in r and r[key] is not None and np.isfinite(r[key]) and r.get("epoch") is not None]
            if pts:
                x, y = zip(*pts)
                curves.setdefault(algo, {})[part] = (list(x), list(y))
    return fold, curves


def draw_bellman_curves(results: RunResults, *, fold: int | None = None, algorithms: Sequence[str] = ABLATION) -> Any:
    """Figure 2 as a matplotlib figure (see :func:`bellman_curve_data`); ``None`` without histories."""
    fold, curves = bellman_curve_data(results, fold=fold, algorithms=algorithms)
    if not curves:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for i, (algo, parts) in enumerate(curves.items()):
        for part, style in (("test", "-"), ("train", "--")):
            if part in parts:
                x, y = parts[part]
                ax.plot(x, y, style, color=f"C{i}", marker="o" if len(x) < 30 else None, ms=3,
                        label=f"{display(algo)} ({part})", gid=f"{algo}:{part}")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("epoch")
    ax.set_ylabel("Bellman residual (eq. 2)")
    ax.set_yscale("log")
    ax.set_title(f"Bellman residual vs training epochs, fold {fold}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def bellman_curve_figure(
    results: RunResults, path: Path, *, fold: int | None = None, algorithms: Sequence[str] = ABLATION
) -> Path | None:
    """Bellman residual against epoch on one fold (the paper's Figure 2), one curve per algorithm.

    Solid: test fold; dashed: training fold. Algorithms without a history are skipped; if
    none has one, no figure is written and ``None`` is returned.
    """
    fig = draw_bellman_curves(results, fold=fold, algorithms=algorithms)
    return None if fig is None else _save(fig, path)


def naturalness_bins(results: RunResults) -> tuple[float, float]:
    """``(bin_width_s, max_duration_s)`` of the run's naturalness KL (``results.meta["naturalness"]``,
    recorded by the pipeline from ``eval.naturalness``; the evaluator's defaults otherwise)."""
    nat = results.meta.get("naturalness") or {}
    if "bin_width_s" in nat and "max_duration_s" in nat:
        return float(nat["bin_width_s"]), float(nat["max_duration_s"])
    from evaluation.config import NaturalnessConfig

    d = NaturalnessConfig()
    return float(d.bin_width_s), float(d.max_duration_s)


def duration_histogram_data(results: RunResults, action: str = "laugh", *, bin_width_s: float | None = None,
                            max_duration_s: float | None = None) -> dict[str, Any]:
    """What the duration histogram plots: the KL's bins and each series' share of segments per bin.

    The bins are those the naturalness KL compares (``eval.naturalness``): width
    ``bin_width_s`` from 0 to ``max_duration_s``, then one overflow bin for longer segments
    (drawn as ``[max_duration_s, max_duration_s + bin_width_s)``).

    Returns:
        ``{"edges": [n_bins + 1] (finite), "bin_width_s", "max_duration_s", "series": {name:
        shares per bin, summing to 1}, "counts": {name: segments}, "max": {name: longest},
        "xmax": right edge of the last bin holding any segment}``; ``series`` is empty when no
        series has a segment. Series: ``human`` first, then every trained algorithm with
        segments of ``action``.
    """
    w0, m0 = naturalness_bins(results)
    w = float(bin_width_s if bin_width_s is not None else w0)
    mx = float(max_duration_s if max_duration_s is not None else m0)
    n = int(np.ceil(mx / w - 1e-9))
    kl_edges = np.concatenate([np.arange(n + 1) * w, [np.inf]])  # evaluation.naturalness.histogram_edges
    edges = np.concatenate([np.arange(n + 1) * w, [n * w + w]])
    out: dict[str, Any] = {"edges": edges, "bin_width_s": w, "max_duration_s": mx, "series": {}, "counts": {}, "max": {},
                           "xmax": float(edges[1])}
    last = 0
    for algo in [HUMAN, *results.algorithms()]:
        d = np.concatenate([np.asarray(f.durations.get(action, []), dtype=np.float64) for f in results.of(algo)] or [np.zeros(0)])
        if not d.size:
            continue
        counts, _ = np.histogram(d, bins=kl_edges)
        out["series"][algo] = counts / counts.sum()
        out["counts"][algo] = int(d.size)
        out["max"][algo] = float(d.max())
        last = max(last, int(np.flatnonzero(counts)[-1]))
    out["xmax"] = float(edges[last + 1])
    return out


def draw_duration_histogram(results: RunResults, action: str = "laugh", **bins: Any) -> Any:
    """The duration histogram as a matplotlib figure (see :func:`duration_histogram_data`)."""
    data = duration_histogram_data(results, action, **bins)
    if not data["series"]:
        return None
    edges, w, mx = data["edges"], data["bin_width_s"], data["max_duration_s"]
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for i, (algo, share) in enumerate(data["series"].items()):
        human = algo == HUMAN
        ax.stairs(share, edges, fill=human, alpha=0.35 if human else 1.0, color="0.4" if human else f"C{i}",
                  linewidth=1.5, label=f"{display(algo)} (n={data['counts'][algo]}, max {data['max'][algo]:.1f} s)",
                  gid=algo)
    ax.set_xlim(0.0, data["xmax"])
    overflow = data["xmax"] > mx
    ax.set_xlabel(f"{action} duration (s); bins of {w:g} s as in the KL"
                  + (f"; the last bin holds every segment >= {mx:g} s" if overflow else ""))
    ax.set_ylabel("share of segments")
    ax.set_title(f"{action} durations: policies vs human (test folds)")
    ax.legend(fontsize=8)
    return fig


def duration_histogram_figure(results: RunResults, path: Path, *, action: str = "laugh", bin_width_s: float | None = None,
                              max_duration_s: float | None = None) -> Path | None:
    """Histograms of the backchannel durations of each policy against the human's (pooled over
    folds), on the naturalness KL's bins; ``None`` (no file) when there is no segment."""
    fig = draw_duration_histogram(results, action, bin_width_s=bin_width_s, max_duration_s=max_duration_s)
    return None if fig is None else _save(fig, path)


def timeline_figure(timeline: dict[str, Any], path: Path) -> Path | None:
    """One test dialog: the partner's speech and cues, the agent's actions, the reward (see
    :func:`draw_timeline`); ``None`` (no file) without timeline data."""
    fig = draw_timeline(timeline)
    return None if fig is None else _save(fig, path)


def draw_timeline(timeline: dict[str, Any]) -> Any:
    """One test dialog as a matplotlib figure: partner row, action tracks, reward.

    ``timeline`` keys: ``dialog``, ``agent`` (int), ``time`` (frame end times, s), ``reward``
    (the agent's reward per frame), ``recorded_action`` (the logged actions), ``policy_action``
    (``{algorithm: actions}``), ``action_names``, ``partner_turns`` (``[[start, end], ...]``),
    ``partner_events`` (``{type: [[start, end], ...]}``), optional ``cues`` (times of the
    partner's laughable cues, simulated data only).
    """
    if not timeline or not timeline.get("time"):
        return None
    t = np.asarray(timeline["time"], dtype=np.float64)
    names = list(timeline.get("action_names") or ["none", "bc"])
    policies: dict[str, Sequence[int]] = dict(timeline.get("policy_action") or {})
    plt = _pyplot()
    n_rows = 3
    fig, axes = plt.subplots(n_rows, 1, figsize=(10, 6.5), sharex=True,
                             gridspec_kw={"height_ratios": [1.2, 1.0 + 0.4 * len(policies), 1.2]})
    ax = axes[0]
    for s, e in timeline.get("partner_turns", []):
        ax.axvspan(s, e, ymin=0.55, ymax=0.95, color="C0", alpha=0.5, lw=0, gid="partner_turn")
    ev_types = sorted(timeline.get("partner_events", {}))
    for j, typ in enumerate(ev_types):
        for s, e in timeline["partner_events"][typ]:
            ax.plot([s, max(e, s + 0.05)], [0.35 - 0.08 * j] * 2, color=f"C{j + 2}", lw=4, solid_capstyle="butt",
                    gid=f"event:{typ}")
        ax.plot([], [], color=f"C{j + 2}", lw=4, label=f"partner {typ}")
    for c in timeline.get("cues", []):
        ax.axvline(c, color="C3", ls=":", lw=1, gid="cue")
    if timeline.get("cues"):
        ax.plot([], [], color="C3", ls=":", label="laughable cue")
    ax.plot([], [], color="C0", lw=6, alpha=0.5, label="partner speech")
    ax.set_yticks([])
    ax.set_ylim(0, 1)
    fig.suptitle(f"dialog {timeline.get('dialog', '?')}, agent {timeline.get('agent', '?')}: partner, actions, reward")
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=7, ncol=6, frameon=False)

    ax = axes[1]
    tracks = [("recorded (behaviour)", timeline.get("recorded_action", []))] + [(display(a), v) for a, v in policies.items()]
    for i, (label, acts) in enumerate(tracks):
        acts = np.asarray(acts, dtype=np.int64)
        if acts.size != t.size:
            continue
        y = len(tracks) - 1 - i
        for k in range(1, len(names)):
            on = acts == k
            if on.any():
                ax.fill_between(t, y + 0.1, y + 0.9, where=on, step="pre", color=f"C{k + 4}", alpha=0.8, lw=0,
                                gid=f"track:{label}:{names[k]}")
    for k in range(1, len(names)):
        ax.plot([], [], color=f"C{k + 4}", lw=6, label=names[k])
    ax.set_yticks([len(tracks) - 1 - i + 0.5 for i in range(len(tracks))])
    ax.set_yticklabels([lab for lab, _ in tracks], fontsize=8)
    ax.set_ylim(0, len(tracks))
    ax.legend(loc="upper right", fontsize=7, ncol=len(names))

    ax = axes[2]
    ax.plot(t, np.asarray(timeline.get("reward", np.zeros_like(t)), dtype=np.float64), color="k", lw=1, gid="reward")
    ax.set_ylabel("reward\n(partner pace, CE/s)", fontsize=8)
    ax.set_xlabel("time (s)")
    ax.grid(True, alpha=0.3)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig
