"""A recorded simulated dialog: its events, turns, engagement trace and the latent-state checkpoints.

:func:`record_dialog` runs the model under the behaviour policy for a whole dialog and renders
its audio and head motion; :class:`Recording` is what ``sim/<dialog>.npz`` stores, enough to
restore the exact latent state of any frame (a checkpoint every ``checkpoint_every`` frames,
then a replay of at most that many frames).

Examples:
    >>> from dyad.simulate.config import SimConfig
    >>> rec, audio, head = record_dialog(SimConfig(minutes=0.1), seed=0, dialog_index=0, session_index=0)
    >>> audio.shape
    (2, 96000)
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from dyad.atomic import atomic_path
from dyad.corpus.model import Event, Turn
from dyad.simulate.config import BACKCHANNEL_TYPES, SimConfig, sim_config_from
from dyad.simulate.model import CONTROL_FIELDS, DyadModel, frame_time, pseudo_text
from dyad.simulate.synthesis import Synthesizer

__all__ = ["Recording", "record_dialog", "EVENT_TYPES", "FORMAT_VERSION"]

#: Event type codes of the recording's event table.
EVENT_TYPES: tuple[str, ...] = BACKCHANNEL_TYPES + ("gaze_at_partner",)
_CODE = {t: k for k, t in enumerate(EVENT_TYPES)}
FORMAT_VERSION = 1


@dataclass
class Recording:
    """Everything needed to restore and replay one simulated dialog.

    Attributes:
        cfg: the simulator config the dialog was generated with.
        seed: corpus seed.
        dialog_index: global dialog index (keys the noise streams).
        session_index: session index (keys the speaker traits).
        dialog_id: the dialog's id in the written corpus.
        n_frames: frames of the dialog.
        checkpoint_frames: (k,) frames with a stored state (multiples of ``checkpoint_every``).
        states: float64 (k, S) model state vectors at those frames (start of the frame).
        carries: float64 (k, 2, len(CARRY_FIELDS)) synthesis carries at those frames.
        events: int64 (m, 4) rows ``speaker, type code, start frame, end frame`` (end exclusive).
        turns: int64 (n, 5) rows ``speaker, start frame, end frame, laughable, question``.
        engagement: float32 (n_frames, 2) latent engagement after each frame.
        has_controls: the states and carries include the synthesis state (the dialog was
            recorded with audio). ``False`` for a latent-only recording
            (``record_dialog(audio=False)``): its checkpoints restore events and engagement
            exactly, but their syllable plan, f0, head angles and synthesis carries are stale,
            so audio cannot be rendered from them (``InteractivePartner`` refuses).
    """

    cfg: SimConfig
    seed: int
    dialog_index: int
    session_index: int
    dialog_id: str
    n_frames: int
    checkpoint_frames: np.ndarray
    states: np.ndarray
    carries: np.ndarray
    events: np.ndarray
    turns: np.ndarray
    engagement: np.ndarray
    has_controls: bool = True

    @property
    def hop(self) -> float:
        return self.cfg.hop_s

    def event_objects(self, speaker: int, *, before: int | None = None) -> list[Event]:
        """The speaker's events as :class:`Event` (only those ended before frame ``before``)."""
        hop = self.hop
        rows = self.events[self.events[:, 0] == speaker]
        if before is not None:
            rows = rows[rows[:, 3] < before]
        return [Event(EVENT_TYPES[c], frame_time(s, hop), frame_time(e, hop), "simulator", 0.0) for _, c, s, e in rows.tolist()]

    def turn_objects(self, speaker: int, *, before: int | None = None) -> list[Turn]:
        """The speaker's turns as :class:`Turn` (only those ended before frame ``before``)."""
        hop = self.hop
        rows = self.turns[self.turns[:, 0] == speaker]
        if before is not None:
            rows = rows[rows[:, 2] < before]
        rate = self.cfg.turns.syllable_rate_hz
        return [
            Turn(frame_time(s, hop), frame_time(e, hop), pseudo_text(self.seed, self.dialog_index, speaker, s, (e - s) * hop, rate), "")
            for _, s, e, _, _ in rows.tolist()
        ]

    def to_dialog(self, dialog_id: str | None = None) -> "Dialog":
        """The recorded dialog without audio (turns and events as the writer stores them)."""
        from dyad.corpus.model import Dialog, Speaker

        roles = ("F", "M")
        speakers = tuple(
            Speaker(f"Ses{self.session_index + 1:02d}_{roles[i]}", roles[i], None, self.turn_objects(i), self.event_objects(i))
            for i in (0, 1)
        )
        return Dialog(dialog_id or self.dialog_id or f"sim{self.dialog_index}", f"Session{self.session_index + 1}",
                      speakers, frame_time(self.n_frames, self.hop), {})

    def laughable_cues(self, speaker: int) -> np.ndarray:
        """End frames of the speaker's laughable turns (the cues its partner can laugh at)."""
        rows = self.turns[(self.turns[:, 0] == speaker) & (self.turns[:, 3] == 1)]
        return rows[:, 2].copy()

    # ------------------------------------------------------------------ I/O
    def save(self, path: str | Path) -> Path:
        """Write ``path`` (npz) atomically."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "format_version": FORMAT_VERSION, "config": asdict(self.cfg), "seed": self.seed,
            "dialog_index": self.dialog_index, "session_index": self.session_index,
            "dialog_id": self.dialog_id, "n_frames": self.n_frames, "event_types": list(EVENT_TYPES),
            "has_controls": bool(self.has_controls),
        }
        arrays = {
            "meta": np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8),
            "checkpoint_frames": self.checkpoint_frames, "states": self.states, "carries": self.carries,
            "events": self.events, "turns": self.turns, "engagement": self.engagement,
            # laughable-cue times (s) per speaker, for reports that mark them on timelines
            "cue_times_0": self.laughable_cues(0) * self.hop, "cue_times_1": self.laughable_cues(1) * self.hop,
        }
        with atomic_path(p) as tmp:
            # np.savez stamps each member with the current time; a fixed stamp keeps the same
            # seed's corpus byte-identical.
            with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
                for name, arr in arrays.items():
                    info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                    info.compress_type = zipfile.ZIP_DEFLATED
                    with zf.open(info, "w", force_zip64=True) as f:
                        np.lib.format.write_array(f, np.ascontiguousarray(arr), allow_pickle=False)
        return p

    @classmethod
    def load(cls, path: str | Path) -> "Recording":
        """Read a ``sim/<dialog>.npz`` file (raises ``ValueError`` naming the file if it is not one)."""
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                meta = json.loads(bytes(z["meta"]).decode())
                arrays = {k: z[k] for k in ("checkpoint_frames", "states", "carries", "events", "turns", "engagement")}
        except (OSError, KeyError, ValueError) as exc:
            raise ValueError(f"{p}: not a simulator state file ({exc})") from exc
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{p}: state file format {meta.get('format_version')}, expected {FORMAT_VERSION}")
        if list(meta.get("event_types", [])) != list(EVENT_TYPES):
            raise ValueError(f"{p}: event type table {meta.get('event_types')} differs from {list(EVENT_TYPES)}")
        return cls(
            cfg=sim_config_from(meta["config"]), seed=int(meta["seed"]), dialog_index=int(meta["dialog_index"]),
            session_index=int(meta["session_index"]), dialog_id=str(meta["dialog_id"]), n_frames=int(meta["n_frames"]),
            # files written before the field existed came from the corpus writer (with audio)
            has_controls=bool(meta.get("has_controls", True)), **arrays,
        )


def record_dialog(
    cfg: SimConfig,
    seed: int,
    dialog_index: int,
    session_index: int,
    *,
    dialog_id: str = "",
    n_frames: int | None = None,
    audio: bool = True,
    on_frames: Callable[[int], None] | None = None,
) -> tuple[Recording, np.ndarray | None, np.ndarray | None]:
    """Simulate one dialog under the behaviour policy.

    Args:
        cfg: simulator config.
        seed, dialog_index, session_index: the keys of the dialog's randomness.
        dialog_id: id stored in the recording.
        n_frames: length (default ``cfg.frames_per_dialog``).
        audio: render audio and head motion. ``False`` is the latent-only path (dynamics
            only, no synthesis controls, for fast statistics and event-level rollouts): the
            events, turns and engagement are identical, but its checkpoints cannot restore
            audio.
        on_frames: called with the number of frames done after each block (progress bars).

    Returns:
        ``(recording, audio, head)``: audio float32 (2, n_frames*400) on the int16 grid and
        head float64 (2, n_frames*3, 3), or ``None`` when ``audio=False``.
    """
    T = cfg.frames_per_dialog if n_frames is None else int(n_frames)
    if T < 1:
        raise ValueError(f"a dialog needs at least one frame, got {T}")
    model = DyadModel(cfg, seed, dialog_index, session_index, action_names=["none"], controls=audio)
    synth = Synthesizer(cfg, model.traits, seed, dialog_index)
    carry = synth.initial_carry()
    K = cfg.checkpoint_every
    spf, hpf = cfg.samples_per_frame, cfg.head_per_frame
    out_audio = np.empty((2, T * spf), dtype=np.float32) if audio else None
    out_head = np.empty((2, T * hpf, 3), dtype=np.float64) if audio else None
    ck_frames, states, carries = [], [], []
    events: list[tuple[int, int, int, int]] = []
    turns: list[tuple[int, int, int, int, int]] = []
    open_turn: dict[int, tuple[int, int, int]] = {}
    engagement = np.empty((T, 2), dtype=np.float32)
    controls = np.empty((K, 2, len(CONTROL_FIELDS)), dtype=np.float64)
    hop = cfg.hop_s
    actions = (-1, -1)
    for t0 in range(0, T, K):
        n = min(K, T - t0)
        ck_frames.append(t0)
        states.append(model.state_vector())
        carries.append(carry.copy())
        for j in range(n):
            o = model.step(actions)
            controls[j] = o.controls
            engagement[t0 + j] = o.engagement
            for i, ev in o.ended:
                events.append((i, _CODE[ev.type], int(round(ev.start / hop)), int(round(ev.end / hop))))
            for i, tu in o.turn_ended:
                s, lf, q = open_turn.pop(i)
                turns.append((i, s, int(round(tu.end / hop)), lf, q))
            for i, tu in o.turn_started:
                st = model.sp[i]
                open_turn[i] = (int(round(tu.start / hop)), st.laughable, st.question)
        if audio:
            a, h, carry = synth.render(t0, controls[:n], carry)
            out_audio[:, t0 * spf : (t0 + n) * spf] = a
            out_head[:, t0 * hpf : (t0 + n) * hpf] = h
        if on_frames is not None:
            on_frames(n)
    # close what is still open at the end of the dialog
    for i, st in enumerate(model.sp):
        for k, name in enumerate(BACKCHANNEL_TYPES):
            a_start = getattr(st, f"a_start{k}")
            if a_start >= 0:
                events.append((i, _CODE[name], a_start, T))
        if st.g_start >= 0:
            events.append((i, _CODE["gaze_at_partner"], st.g_start, T))
        if i in open_turn:
            s, lf, q = open_turn.pop(i)
            turns.append((i, s, T, lf, q))
    ev = np.array(sorted(events, key=lambda r: (r[2], r[0], r[1], r[3])), dtype=np.int64).reshape(-1, 4)
    tu = np.array(sorted(turns, key=lambda r: (r[1], r[0])), dtype=np.int64).reshape(-1, 5)
    rec = Recording(
        cfg=cfg, seed=int(seed), dialog_index=int(dialog_index), session_index=int(session_index),
        dialog_id=dialog_id, n_frames=T, checkpoint_frames=np.array(ck_frames, dtype=np.int64),
        states=np.stack(states), carries=np.stack(carries), events=ev, turns=tu, engagement=engagement,
        has_controls=bool(audio),
    )
    return rec, out_audio, out_head
