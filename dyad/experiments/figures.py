"""The report's PNG figures: the paper's Figure 2, duration histograms, one dialog's timeline.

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


def bellman_curve_figure(
    results: RunResults, path: Path, *, fold: int | None = None, algorithms: Sequence[str] = ABLATION
) -> Path | None:
    """Bellman residual against epoch on one fold (the paper's Figure 2).

    Solid: test fold; dashed: training fold. Algorithms without a history are skipped; if
    none has one, no figure is written and ``None`` is returned.

    Args:
        results: the run's results (``FoldResult.history`` rows with ``epoch`` and
            ``test_bellman_residual`` / ``train_bellman_residual``).
        path: PNG path.
        fold: which fold; default the lowest fold every drawn algorithm has.
        algorithms: which algorithms, in legend order; others trained in the run are added.
    """
    present = [a for a in results.algorithms() if any(f.history for f in results.of(a))]
    order = [a for a in algorithms if a in present] + [a for a in present if a not in algorithms]
    if not order:
        return None
    if fold is None:
        common = set.intersection(*({f.fold for f in results.of(a) if f.history} for a in order))
        fold = min(common) if common else min(f.fold for f in results.of(order[0]) if f.history)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for i, algo in enumerate(order):
        rows = next((f.history for f in results.of(algo) if f.fold == fold and f.history), None)
        if not rows:
            continue
        color = f"C{i}"
        for key, style, label in (("test_bellman_residual", "-", "test"), ("train_bellman_residual", "--", "train")):
            pts = [(r["epoch"], r[key]) for r in rows if key in r and r[key] is not None and np.isfinite(r[key])]
            if pts:
                x, y = zip(*pts)
                ax.plot(x, y, style, color=color, marker="o" if len(pts) < 30 else None, ms=3,
                        label=f"{display(algo)} ({label})")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("epoch")
    ax.set_ylabel("Bellman residual (eq. 2)")
    ax.set_yscale("log")
    ax.set_title(f"Bellman residual vs training epochs, fold {fold}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def duration_histogram_figure(results: RunResults, path: Path, *, action: str = "laugh", bins: int = 30) -> Path | None:
    """Histograms of the backchannel durations of each policy against the human's (pooled over folds)."""
    series: list[tuple[str, np.ndarray]] = []
    for algo in [HUMAN, *results.algorithms()]:
        d = np.concatenate([np.asarray(f.durations.get(action, []), dtype=np.float64) for f in results.of(algo)] or [np.zeros(0)])
        if d.size:
            series.append((algo, d))
    if not series:
        return None
    # Shared bins up to the human's 99th percentile x3 keeps the bulk visible; longer segments
    # are counted in the last bin (the paper's 198 s NFQ laughs would flatten everything).
    human = next((d for a, d in series if a == HUMAN), series[0][1])
    hi = max(float(np.percentile(human, 99)) * 3.0, 1.0)
    edges = np.linspace(0.0, hi, bins + 1)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for i, (algo, d) in enumerate(series):
        ax.hist(np.clip(d, 0, hi), bins=edges, density=True, histtype="step" if algo != HUMAN else "stepfilled",
                alpha=0.35 if algo == HUMAN else 1.0, color="0.4" if algo == HUMAN else f"C{i}",
                linewidth=1.5, label=f"{display(algo)} (n={d.size}, max {d.max():.1f} s)")
    ax.set_xlabel(f"{action} duration (s); last bin holds everything >= {hi:.1f} s")
    ax.set_ylabel("density")
    ax.set_title(f"{action} durations: policies vs human (test folds)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def timeline_figure(timeline: dict[str, Any], path: Path) -> Path | None:
    """One test dialog: the partner's speech and cues, the agent's actions, the reward.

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
        ax.axvspan(s, e, ymin=0.55, ymax=0.95, color="C0", alpha=0.5, lw=0)
    ev_types = sorted(timeline.get("partner_events", {}))
    for j, typ in enumerate(ev_types):
        for s, e in timeline["partner_events"][typ]:
            ax.plot([s, max(e, s + 0.05)], [0.35 - 0.08 * j] * 2, color=f"C{j + 2}", lw=4, solid_capstyle="butt")
        ax.plot([], [], color=f"C{j + 2}", lw=4, label=f"partner {typ}")
    for c in timeline.get("cues", []):
        ax.axvline(c, color="C3", ls=":", lw=1)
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
                ax.fill_between(t, y + 0.1, y + 0.9, where=on, step="pre", color=f"C{k + 4}", alpha=0.8, lw=0)
    for k in range(1, len(names)):
        ax.plot([], [], color=f"C{k + 4}", lw=6, label=names[k])
    ax.set_yticks([len(tracks) - 1 - i + 0.5 for i in range(len(tracks))])
    ax.set_yticklabels([lab for lab, _ in tracks], fontsize=8)
    ax.set_ylim(0, len(tracks))
    ax.legend(loc="upper right", fontsize=7, ncol=len(names))

    ax = axes[2]
    ax.plot(t, np.asarray(timeline.get("reward", np.zeros_like(t)), dtype=np.float64), color="k", lw=1)
    ax.set_ylabel("reward\n(partner pace, CE/s)", fontsize=8)
    ax.set_xlabel("time (s)")
    ax.grid(True, alpha=0.3)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return _save(fig, path)
