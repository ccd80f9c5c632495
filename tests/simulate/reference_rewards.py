"""A small reference implementation of the engagement reward, after /work/shared/reference/engagement.md.

Used by the calibration tests only while ``dyad.rewards`` (engineer D) is not available; it
follows the same defaults as ``dyad.rewards.RewardConfig``: adjacency pairs (gap < 1.0 s or
overlap < 0.5 s), backchannels (laugh/smile/nod/shake during the partner's turn or within 1 s
after it; only the partner's own count), mutual gaze (returned within 2 s), joint CEs count for
both, each CE counted once at completion, pace over the past 15 s.
"""

from __future__ import annotations

import numpy as np

from dyad.corpus.model import Dialog
from dyad.timebase import n_frames

BACKCHANNELS = ("laugh", "smile", "nod", "shake")


def connection_events(dialog: Dialog) -> list[tuple[str, float, int]]:
    """``(type, completion time, party)`` of every CE in a dialog."""
    ces: list[tuple[str, float, int]] = []
    for r in (0, 1):
        other = dialog.speakers[1 - r].turns
        ends = np.array([t.end for t in other])
        starts = np.array([t.start for t in other])
        for u in dialog.speakers[r].turns:
            if len(ends) and np.any((starts < u.start) & (ends >= u.start - 1.0) & (ends <= u.start + 0.5)):
                ces.append(("adjacency_pair", u.start, r))
    for p in (0, 1):
        turns = dialog.speakers[1 - p].turns
        for e in dialog.speakers[p].events:
            if e.type not in BACKCHANNELS:
                continue
            if any(e.start < t.end + 1.0 and e.end > t.start for t in turns):
                ces.append(("backchannel", e.end, p))
    gz = [[e for e in s.events if e.type == "gaze_at_partner"] for s in dialog.speakers]
    for y in (0, 1):
        for g in gz[y]:
            for h in gz[1 - y]:
                if h.start <= g.start < h.end and g.start - h.start <= 2.0:
                    ces.append(("mutual_gaze", g.start, y))
                    break
    return ces


def agent_rewards(dialog: Dialog, cfg: object = None, hop_s: float = 0.025, window_s: float = 15.0) -> np.ndarray:
    """float32 (2, T): row i = pace of speaker i's partner (partner's backchannels, all joint CEs)."""
    T = n_frames(dialog.duration, hop_s)
    stamps = (np.arange(T) + 1.0) * hop_s
    out = np.zeros((2, T), dtype=np.float32)
    ces = connection_events(dialog)
    for i in (0, 1):
        times = np.sort(np.array([t for typ, t, party in ces if typ != "backchannel" or party == 1 - i]))
        hi = np.searchsorted(times, stamps + 1e-9, side="right")
        lo = np.searchsorted(times, stamps - window_s + 1e-9, side="right")
        out[i] = (hi - lo) / window_s
    return out
