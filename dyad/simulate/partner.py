"""The interactive partner: step the simulated dyad one 25 ms frame at a time, restore any frame.

This is the simulator's step API (``/work/notes/CONTRACTS.md``): the two-agent environment
uses it for its simulated mode and the evaluation computes ground-truth values by
``restore`` + rollout. ``actions[i]`` is speaker ``i``'s action index in the action space
(``0`` = none, else the backchannel ``action_names[a]`` is produced during this frame), or
``-1`` to let the behaviour policy act for that speaker.

Timing conventions: ``step`` simulates frame ``t = partner.frame`` (the interval
``[t*hop, (t+1)*hop)``) and returns its audio. An event that starts in frame ``t`` is in
``started`` of that step (with ``end == start``: the end is not known yet); an event whose
last frame was ``t-1`` is in ``ended`` of step ``t`` with ``end = t*hop`` (an agent decides at
frame ``t`` whether its laugh goes on, so the end is only known then). Turns are reported the
same way in ``turn_started`` / ``turn_ended``.

Examples:
    >>> p = InteractivePartner(seed=0, dialog_index=0, duration_s=30.0)
    >>> s = p.step([0, -1])          # speaker 0 does nothing, speaker 1 follows its behaviour
    >>> s.audio.shape, s.frame
    ((2, 400), 0)
    >>> p.restore(0); p.frame
    0
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dyad.corpus.model import AudioChannel, Dialog, Event, HeadMotion, Speaker, Turn
from dyad.simulate.config import BACKCHANNEL_TYPES, SimConfig, sim_config_from
from dyad.simulate.model import DyadModel, frame_time
from dyad.simulate.recording import EVENT_TYPES, Recording, record_dialog
from dyad.simulate.synthesis import Synthesizer

_LATENT_ONLY = (
    "{rec}: the recording is latent-only (recorded with audio=False): its checkpoints hold no "
    "synthesis state, so audio rendered from them would be wrong; build the partner with "
    "audio=False, or record the dialog with audio (record_dialog(..., audio=True) or the corpus writer)"
)
from dyad.timebase import n_frames as _n_frames

__all__ = ["InteractivePartner", "SimStep"]


@dataclass
class SimStep:
    """One frame of the interactive simulation.

    Attributes:
        frame: the frame index ``t`` this step simulated.
        audio: float32 (2, 400): the frame's audio of each speaker's microphone channel
            (own voice plus crosstalk; zeros when the partner was built with ``audio=False``).
        started: ``(speaker, Event)`` events starting in this frame (``end == start``).
        ended: ``(speaker, Event)`` events whose last frame was ``t - 1``.
        engagement: float (2,) latent engagement after the frame.
        turn_started: ``(speaker, Turn)`` turns starting in this frame (``end`` = planned end).
        turn_ended: ``(speaker, Turn)`` turns whose last frame was ``t - 1``.
        head: float64 (2, 3, 3) head rotation samples (pitch, roll, yaw) of the frame, or ``None``.
        actions: int64 (2,): the action index each speaker actually produced in this frame
            (the behaviour policy's choice where ``-1`` was passed), in ``action_names``.
    """

    frame: int
    audio: np.ndarray
    started: list[tuple[int, Event]]
    ended: list[tuple[int, Event]]
    engagement: np.ndarray
    turn_started: list[tuple[int, Turn]] = field(default_factory=list)
    turn_ended: list[tuple[int, Turn]] = field(default_factory=list)
    head: np.ndarray | None = None
    actions: np.ndarray | None = None


class InteractivePartner:
    """Both simulated speakers of one dialog, steppable and restorable.

    Args:
        cfg: simulator config (default ``SimConfig()``); a mapping is accepted.
        seed: corpus seed.
        dialog_index: global dialog index (keys the noise).
        duration_s: length of the dialog's recording (the behaviour-policy trajectory that
            ``restore`` and ``recorded_actions`` refer to); default ``cfg.minutes``.
        session_index: keys the speakers' traits (default ``dialog_index // dialogs_per_session``).
        action_names: names of the action indices (default ``cfg.action_names``), e.g.
            ``("none", "laugh")`` or ``("none", "laugh", "nod", "smile")``.
        audio: render audio and head motion (``False`` is faster, for event-level rollouts).
        recording: an existing recording of this dialog (``from_dialog`` passes it); ``None``
            computes it lazily on the first ``restore`` / ``recorded_actions``. With
            ``audio=True`` it must have been recorded with audio (a latent-only recording
            raises ``ValueError``: its checkpoints hold no synthesis state).

    Examples:
        >>> p = InteractivePartner(seed=1, dialog_index=4, duration_s=20.0, audio=False)
        >>> for _ in range(80):
        ...     s = p.step([-1, -1])
        >>> p.frame
        80
    """

    def __init__(
        self,
        cfg: SimConfig | Any = None,
        seed: int = 0,
        dialog_index: int = 0,
        duration_s: float | None = None,
        *,
        session_index: int | None = None,
        action_names: Sequence[str] | None = None,
        audio: bool = True,
        recording: Recording | None = None,
        dialog_id: str = "",
    ) -> None:
        self.cfg = sim_config_from(cfg)
        self.seed = int(seed)
        self.dialog_index = int(dialog_index)
        self.session_index = int(dialog_index // self.cfg.dialogs_per_session if session_index is None else session_index)
        self.duration_s = float(self.cfg.minutes * 60.0 if duration_s is None else duration_s)
        self.n_frames = _n_frames(self.duration_s, self.cfg.hop_s)
        self.action_names = tuple(self.cfg.action_names if action_names is None else action_names)
        self.audio = bool(audio)
        self.dialog_id = dialog_id
        # without audio the synthesis controls are not needed: the latent-only path is faster
        self.model = DyadModel(self.cfg, self.seed, self.dialog_index, self.session_index, self.action_names,
                               controls=self.audio)
        self.synth = Synthesizer(self.cfg, self.model.traits, self.seed, self.dialog_index)
        if self.audio and recording is not None and not recording.has_controls:
            raise ValueError(_LATENT_ONLY.format(rec=recording.dialog_id or f"dialog {recording.dialog_index}"))
        self._recording = recording
        self._name_index = {n: k for k, n in enumerate(self.action_names)}
        #: (action index, state field telling whether that backchannel is on)
        self._action_fields = [(k, f"a_start{BACKCHANNEL_TYPES.index(n)}") for k, n in enumerate(self.action_names) if k > 0]
        self._silence = np.zeros((2, self.cfg.samples_per_frame), dtype=np.float32)
        self._reset_to_start()

    # ---------------------------------------------------------------- creation
    @classmethod
    def from_dialog(
        cls, dialog: Dialog, cfg: SimConfig | Any = None, *, action_names: Sequence[str] | None = None, audio: bool = True
    ) -> "InteractivePartner":
        """The partner of a dialog read from a simulated corpus (``dialog.metadata["sim_state"]``).

        Args:
            dialog: a dialog of ``read_corpus("simulated", ...)``.
            cfg: override the recorded simulator config (e.g. another response model);
                ``None`` keeps the recorded one, so ``restore`` reproduces the recording.
            action_names: action index names (default: the config's).
            audio: render audio.

        Raises:
            ValueError: the dialog has no ``sim_state`` (not a simulated dialog).
        """
        path = dialog.metadata.get("sim_state")
        if not path:
            raise ValueError(f"dialog {dialog.id}: no metadata['sim_state']; read it with read_corpus('simulated', root=...)")
        p = cls.from_state_file(path, cfg, action_names=action_names, audio=audio)
        p.dialog = dialog
        return p

    @classmethod
    def from_state_file(
        cls, path: str | Path, cfg: SimConfig | Any = None, *, action_names: Sequence[str] | None = None, audio: bool = True
    ) -> "InteractivePartner":
        """The partner of a ``sim/<dialog>.npz`` state file."""
        rec = Recording.load(path)
        use_cfg = rec.cfg if cfg is None else sim_config_from(cfg)
        return cls(
            use_cfg, rec.seed, rec.dialog_index, rec.n_frames * rec.cfg.hop_s, session_index=rec.session_index,
            action_names=action_names, audio=audio, recording=rec, dialog_id=rec.dialog_id,
        )

    # ------------------------------------------------------------------ state
    @property
    def frame(self) -> int:
        """The next frame :meth:`step` simulates."""
        return self.model.frame

    @property
    def recording(self) -> Recording:
        """The behaviour-policy recording of this dialog (computed on first use if needed)."""
        if self._recording is None:
            # the synthesis carries at the checkpoints need the audio rendered; without audio
            # the dynamics alone are enough (and about 5x faster)
            self._recording, _, _ = record_dialog(
                self.cfg, self.seed, self.dialog_index, self.session_index, n_frames=self.n_frames,
                audio=self.audio, dialog_id=self.dialog_id,
            )
        return self._recording

    def _reset_to_start(self) -> None:
        self.model.reset()
        self.carry = self.synth.initial_carry()
        self._events: list[list[Event]] = [[], []]
        self._turns: list[list[Turn]] = [[], []]
        self._open: list[dict[str, int]] = [{}, {}]

    def restore(self, frame: int) -> None:
        """Put the simulation exactly in the state of the recording at the start of ``frame``.

        Loads the checkpoint at or before ``frame`` and replays the behaviour policy up to it;
        the history (events and turns completed before ``frame``) is the recording's.

        Raises:
            ValueError: ``frame`` is outside ``[0, n_frames]``, or the partner renders audio
                and the recording is latent-only (``Recording.has_controls`` false).
        """
        if not 0 <= frame <= self.n_frames:
            raise ValueError(f"restore: frame {frame} outside the recording [0, {self.n_frames}]")
        rec = self.recording
        if self.audio and not rec.has_controls:
            raise ValueError(_LATENT_ONLY.format(rec=rec.dialog_id or f"dialog {rec.dialog_index}"))
        k = int(np.searchsorted(rec.checkpoint_frames, frame, side="right")) - 1
        f0 = int(rec.checkpoint_frames[k])
        self.model.load_state(rec.states[k])
        self.carry = rec.carries[k].copy()
        self._events = [rec.event_objects(i, before=f0) for i in (0, 1)]
        self._turns = [rec.turn_objects(i, before=f0) for i in (0, 1)]
        self._open = [{}, {}]
        for i, st in enumerate(self.model.sp):
            if st.in_turn:
                self._open[i]["turn"] = st.turn_start
        n = frame - f0
        if n:
            controls = np.empty((n, 2, self.synth_fields), dtype=np.float64)
            for j in range(n):
                out = self.model.step((-1, -1))
                controls[j] = out.controls
                self._record(out)
            if self.audio:
                _, _, self.carry = self.synth.render(f0, controls, self.carry, head=False)

    @property
    def synth_fields(self) -> int:
        from dyad.simulate.model import CONTROL_FIELDS

        return len(CONTROL_FIELDS)

    # ------------------------------------------------------------------- step
    def step(self, actions: Sequence[int]) -> SimStep:
        """Simulate one frame.

        Args:
            actions: per speaker, an action index of ``action_names`` or ``-1`` (behaviour).

        Returns:
            The :class:`SimStep` of the frame.
        """
        t = self.model.frame
        out = self.model.step((int(actions[0]), int(actions[1])))
        self._record(out)
        if self.audio:
            audio, head, self.carry = self.synth.render(t, out.controls[None], self.carry)
            head = head.reshape(2, -1, 3)
            audio = audio.reshape(2, -1)
        else:
            audio, head = self._silence, None
        return SimStep(
            frame=t, audio=audio, started=out.started, ended=out.ended, engagement=out.engagement,
            turn_started=out.turn_started, turn_ended=out.turn_ended, head=head, actions=self._effective_actions(),
        )

    def _effective_actions(self) -> np.ndarray:
        acts = np.zeros(2, dtype=np.int64)
        for i, st in enumerate(self.model.sp):
            for k, field_name in self._action_fields:
                if getattr(st, field_name) >= 0:
                    acts[i] = k
                    break
        return acts

    def _record(self, out: Any) -> None:
        for i, ev in out.ended:
            self._events[i].append(ev)
        for i, tu in out.turn_ended:
            self._turns[i].append(tu)

    # ---------------------------------------------------------------- history
    def history_events(self) -> list[list[Event]]:
        """Per speaker, the events completed so far (in completion order)."""
        return [list(self._events[0]), list(self._events[1])]

    def history_turns(self) -> list[list[Turn]]:
        """Per speaker, the turns completed so far."""
        return [list(self._turns[0]), list(self._turns[1])]

    def open_events(self) -> list[list[Event]]:
        """Per speaker, the events still going on, closed at the current frame."""
        hop, t = self.cfg.hop_s, self.model.frame
        out: list[list[Event]] = [[], []]
        for i, st in enumerate(self.model.sp):
            for k, name in enumerate(BACKCHANNEL_TYPES):
                a = getattr(st, f"a_start{k}")
                if a >= 0:
                    out[i].append(Event(name, frame_time(a, hop), frame_time(t, hop), "simulator", 0.0))
            if st.g_start >= 0:
                out[i].append(Event("gaze_at_partner", frame_time(st.g_start, hop), frame_time(t, hop), "simulator", 0.0))
        return out

    def dialog_so_far(self, *, include_open: bool = False, dialog_id: str | None = None, session: str | None = None) -> Dialog:
        """The simulation so far as a :class:`Dialog` (for ``dyad.rewards`` on a rollout).

        Args:
            include_open: also include events and turns still going on, closed at the
                current frame (a CE counted at completion would then be counted early).
            dialog_id: id of the returned dialog (default the recording's).
            session: session name (default ``Session<k+1>``).

        Raises:
            ValueError: nothing has been simulated yet.
        """
        t = self.model.frame
        if t == 0:
            raise ValueError("dialog_so_far: no frame simulated yet")
        hop = self.cfg.hop_s
        events = self.history_events()
        turns = self.history_turns()
        if include_open:
            for i, evs in enumerate(self.open_events()):
                events[i].extend(evs)
            for i, st in enumerate(self.model.sp):
                if st.in_turn:
                    turns[i].append(Turn(frame_time(st.turn_start, hop), frame_time(t, hop), "", ""))
        roles = ("F", "M")
        sess = session or f"Session{self.session_index + 1}"
        speakers = tuple(
            Speaker(f"Ses{self.session_index + 1:02d}_{roles[i]}", roles[i], None,
                    sorted(turns[i], key=lambda u: (u.start, u.end)),
                    sorted(events[i], key=lambda e: (e.start, e.end, e.type)))
            for i in (0, 1)
        )
        return Dialog(dialog_id or self.dialog_id or f"sim{self.dialog_index}", sess, speakers, frame_time(t, hop),
                      {"sim_frame": t})

    # -------------------------------------------------------------- recording
    def recorded_actions(self, action_space: Any = None) -> np.ndarray:
        """The behaviour policy's action labels of the recording, int64 (2, n_frames).

        Args:
            action_space: a ``dyad.actions`` action space (its ``labels`` are used on the
                recorded dialog), or ``None`` to label with this partner's ``action_names``
                directly from the recording (frame-exact; where two controlled backchannels
                overlap, the one listed later in ``action_names`` wins).
        """
        if action_space is not None and hasattr(action_space, "labels"):
            dialog = getattr(self, "dialog", None) or self._recorded_dialog()
            return np.stack([np.asarray(action_space.labels(dialog, i, hop_s=self.cfg.hop_s), dtype=np.int64) for i in (0, 1)])
        rec = self.recording
        labels = np.zeros((2, rec.n_frames), dtype=np.int64)
        for k, name in enumerate(self.action_names[1:], start=1):
            code = EVENT_TYPES.index(name)
            for s, c, a, b in rec.events[rec.events[:, 1] == code].tolist():
                labels[s, a:b] = k
        return labels

    def _recorded_dialog(self) -> Dialog:
        return self.recording.to_dialog()

    # ----------------------------------------------------------------- latent
    def engagement(self) -> np.ndarray:
        """Current latent engagement of both speakers, float64 (2,)."""
        return self.model.engagement()

    def cue_window(self, speaker: int) -> tuple[int, int, bool]:
        """Latent: frames ``[first, last]`` of the laugh window at ``speaker``'s earliest laughable
        cue whose window is still open and unused, else at its latest cue, and whether a timed
        laugh already used it (oracle policies read this).

        A quick laughable turn can follow a laughable turn while the first cue's window is
        still open; both windows count (:meth:`cue_windows`), and this returns the older one
        until it is used or closed.
        """
        windows = self.cue_windows(speaker)
        t = self.model.frame
        for first, last, used in windows:
            if not used and t <= last:
                return first, last, used
        return windows[-1]

    def cue_windows(self, speaker: int) -> list[tuple[int, int, bool]]:
        """Latent: ``[(first, last, used)]`` of ``speaker``'s previous and latest laughable cue, oldest first."""
        s = self.model.sp[speaker]
        m = self.model
        return [
            (s.prev_cue_frame - m._cue_pre, s.prev_cue_frame + m._cue_post, bool(s.prev_cue_used)),
            (s.cue_frame - m._cue_pre, s.cue_frame + m._cue_post, bool(s.cue_used)),
        ]

    def turn_end(self, speaker: int) -> int:
        """Latent: the (planned) end frame of ``speaker``'s current turn, else of its last turn
        (``-1`` before its first turn): the cue of a laughable turn, the plain end of any other
        (cue-blind reference policies read this)."""
        return int(self.model.sp[speaker].turn_end)

    def open_before(self, frame: int) -> bool:
        """Whether a turn or a gaze that started before ``frame`` is still going on."""
        return any(
            (st.in_turn and st.turn_start < frame) or (0 <= st.g_start < frame) for st in self.model.sp
        )

    def speaking(self, speaker: int) -> bool:
        """Latent: whether ``speaker`` holds a turn at the start of the next frame."""
        return bool(self.model.sp[speaker].in_turn)
