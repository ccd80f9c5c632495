"""Configuration of the corpus readers (``conf/corpus/<reader>.yaml`` has exactly these keys).

Each reader config carries a ``reader`` field naming the registered reader, so a composed
config selects the reader and its options in one place::

    corpus = read_corpus_from_config(cfg.corpus)   # cfg.corpus: GenericConfig | IemocapConfig

All other fields are keyword arguments of the reader (``read_generic(**fields)``,
``read_iemocap(**fields)``).

Hydra binding: importing this module stores each schema in Hydra's ConfigStore as
``schema/corpus/<reader>``, which ``conf/corpus/<reader>.yaml`` extends. The composed corpus
node is then typed (an unknown key or a wrong type fails at compose time) and its
user-keyed maps (:data:`OPEN_KEYS`: ``channel_overrides``, ``mocap_aliases``,
``annotations.tiers``) accept new keys, so these overrides work as typed::

    dyad run corpus=iemocap corpus.channel_overrides.Ses01M_script01_1=FM
    dyad run corpus=iemocap 'corpus.channel_overrides={Ses01M_script01_1: FM}'
    dyad run corpus=generic '+corpus.annotations.tiers={Smile A: "0:smile"}'   # + works too
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any, Mapping

from dyad.corpus.model import KNOWN_EVENT_TYPES, Corpus

__all__ = [
    "OPEN_KEYS",
    "AnnotationConfig",
    "GenericConfig",
    "IemocapConfig",
    "coerce_config",
    "read_corpus_from_config",
    "register_corpus_schemas",
    "schema_node",
]


@dataclass
class AnnotationConfig:
    """How ELAN ``.eaf`` / Praat ``.TextGrid`` tiers and extra event tables become events.

    Args:
        dir: an extra folder of annotation files: ``<dialog>.eaf``, ``<dialog>.TextGrid`` and
            events tables (``*.tsv`` / ``*.csv`` with columns dialog, speaker, type, start,
            end, [source], [precision]). ``None``: none. For the generic reader this is in
            addition to ``ROOT/annotations/``; for IEMOCAP it is the only source of smiles,
            gaze and annotated nods (they are not in the release).
        tiers: explicit tier map, ``{tier name: "SPEAKER:TYPE"}``. SPEAKER is a speaker id
            (``Ses01_F``), a role (``F``) or an index (``0``/``1``); TYPE is an event type, or
            ``*`` to take the type from each annotation's value (lower-cased).
        auto_map: also map tiers named ``<speaker><sep><type>`` (e.g. ``F_smile``,
            ``Ses01_M:gaze_at_partner``) when TYPE is in ``event_types``.
        separators: characters accepted as ``<sep>`` by ``auto_map``.
        event_types: event types ``auto_map`` and ``*`` tiers accept; other values are
            reported as skips.
        precision_s: temporal precision recorded on annotation events (ELAN stores ms).
        skip_empty_values: drop annotations whose value is empty (ELAN leaves empty
            annotations behind when an annotator deletes the label but not the span).
    """

    dir: str | None = None
    tiers: dict[str, str] = field(default_factory=dict)
    auto_map: bool = True
    separators: str = "_:/ -"
    event_types: list[str] = field(default_factory=lambda: list(KNOWN_EVENT_TYPES))
    precision_s: float = 0.001
    skip_empty_values: bool = False


@dataclass
class GenericConfig:
    """Options of the ``generic`` reader (the folder layout is in ``docs/data.md``).

    Args:
        reader: registry name, ``"generic"``.
        root: the corpus folder (holding ``speakers.tsv`` or ``speakers.csv``).
        strict: raise :class:`~dyad.corpus.errors.ParseError` on the first malformed line
            instead of skipping and reporting it.
        annotations: ELAN/TextGrid tier mapping and extra annotation folder.
        default_precision_s: precision of events whose table has no ``precision`` value.
        duration_mismatch_tol_s: the two speakers' audio may differ by this much before a
            warning; the dialog always takes the shorter length, so both channels share
            one clock and per-frame arrays line up.
        cache_dir: folder for a parsed-corpus cache keyed by these options and every input
            file's size and mtime (``None``: no cache). Audio is never cached, only parsed.
    """

    reader: str = "generic"
    root: str = "???"
    strict: bool = False
    annotations: AnnotationConfig = field(default_factory=AnnotationConfig)
    default_precision_s: float = 0.0
    duration_mismatch_tol_s: float = 0.05
    cache_dir: str | None = None


@dataclass
class IemocapConfig:
    """Options of the ``iemocap`` reader (layout: ``docs/data.md``, IEMOCAP section).

    Args:
        reader: registry name, ``"iemocap"``.
        root: the ``IEMOCAP_full_release`` folder (holding ``Session1`` .. ``Session5``).
        sessions: sessions to read (``["Session1", ...]``); empty = all found.
        dialogs: dialog ids to read; empty = all found.
        strict: raise on malformed lines (transcription lines that are not utterances are
            always skipped and counted: the release contains them by design).
        channel_map: ``"auto"`` (decide each dialog from energy inside each speaker's turns),
            ``"FM"`` (channel 0 = female actor) or ``"MF"``.
        channel_overrides: per-dialog ``{dialog: "FM"|"MF"}``, applied over ``channel_map``.
        channel_probe_s: seconds of each speaker's solo speech read per dialog to decide the
            channel map (reads only those spans, never the whole file).
        channel_ambiguous_db: a decision whose energy margin is below this many dB is kept
            but flagged ``ambiguous`` and warned about.
        laugh_token: forced-alignment token of a laugh.
        laugh_tag: transcription tag of a laugh.
        alignment_frame_s: frame length of the forced alignment (Sphinx: 10 ms).
        laugh_merge_gap_s: consecutive laugh rows of one utterance closer than this are
            merged into one laugh (0: merge only rows that touch).
        coarse_source: ``source`` of laughs taken from a tagged utterance's span.
        fine_source: ``source`` of laughs from the forced alignment.
        mocap_aliases: dialogs whose motion capture is stored under another dialog's name
            (the release's ``Ses05M_script01_1b`` quirk).
        mocap_rate_hz: nominal motion-capture frame rate.
        mocap_angle_names: header names of the head rotation columns, in model order.
        mocap_angle_columns: 0-based column positions used when the header lacks the names.
        mocap_time_column: 0-based column of the time stamp.
        include_xx_turns: keep out-of-turn ``XX`` utterances as turns of their speaker.
        emotions: read ``EmoEvaluation`` labels into ``dialog.metadata["emotions"]``.
        annotations: extra annotation files (smiles, gaze, nods) merged into the dialogs.
        cache_dir: folder for a parsed-corpus cache keyed by these options and every input
            file's size and mtime (``None``: no cache). Audio is never cached, only parsed.
    """

    reader: str = "iemocap"
    root: str = "???"
    sessions: list[str] = field(default_factory=list)
    dialogs: list[str] = field(default_factory=list)
    strict: bool = False
    channel_map: str = "auto"
    channel_overrides: dict[str, str] = field(default_factory=dict)
    channel_probe_s: float = 60.0
    channel_ambiguous_db: float = 1.0
    laugh_token: str = "++LAUGHTER++"
    laugh_tag: str = "[LAUGHTER]"
    alignment_frame_s: float = 0.01
    laugh_merge_gap_s: float = 0.0
    coarse_source: str = "transcription"
    fine_source: str = "forced_alignment"
    mocap_aliases: dict[str, str] = field(default_factory=lambda: {"Ses05M_script01_1b": "Ses05M_script01_1"})
    mocap_rate_hz: float = 120.0
    mocap_angle_names: list[str] = field(default_factory=lambda: ["pitch", "roll", "yaw"])
    mocap_angle_columns: list[int] = field(default_factory=lambda: [2, 3, 4])
    mocap_time_column: int = 1
    include_xx_turns: bool = True
    emotions: bool = True
    annotations: AnnotationConfig = field(default_factory=AnnotationConfig)
    cache_dir: str | None = None


def coerce_config(cls: type, options: Mapping[str, Any] | Any) -> Any:
    """Build dataclass ``cls`` from a mapping, an OmegaConf node or an instance of ``cls``.

    Unknown keys raise a ``TypeError`` that lists the valid ones.

    Examples:
        >>> coerce_config(AnnotationConfig, {"tiers": {"Smile A": "0:smile"}}).tiers
        {'Smile A': '0:smile'}
    """
    if isinstance(options, cls):
        return options
    if options is None:
        return cls()
    if not isinstance(options, Mapping) and not is_dataclass(options):
        try:
            from omegaconf import OmegaConf

            options = OmegaConf.to_container(options, resolve=True)
        except Exception as exc:  # pragma: no cover - only for foreign objects
            raise TypeError(f"cannot build {cls.__name__} from {type(options).__name__}") from exc
    if is_dataclass(options):
        options = asdict(options)
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise TypeError(f"{cls.__name__}: unknown option(s) {unknown}; valid: {sorted(names)}")
    kwargs = dict(options)
    for f in fields(cls):
        if f.name == "annotations" and f.name in kwargs:
            kwargs[f.name] = coerce_config(AnnotationConfig, kwargs[f.name])
    return cls(**kwargs)


def read_corpus_from_config(cfg: Any) -> Corpus:
    """Read the corpus a reader config describes (``cfg.reader`` selects the reader).

    Args:
        cfg: a :class:`GenericConfig`, :class:`IemocapConfig`, another reader's config
            dataclass, or a mapping / OmegaConf node with a ``reader`` key.

    Examples:
        >>> corpus = read_corpus_from_config(GenericConfig(root="my_corpus"))  # doctest: +SKIP
    """
    from dyad.corpus.registry import read_corpus

    if is_dataclass(cfg):
        options = {f.name: getattr(cfg, f.name) for f in fields(cfg)}
    elif isinstance(cfg, Mapping):
        options = dict(cfg)
    else:
        from omegaconf import OmegaConf

        options = OmegaConf.to_container(cfg, resolve=True)
    name = options.pop("reader")
    return read_corpus(name, **options)


#: Per reader config: the dict fields keyed by the user (dialog ids, tier names). They stay
#: open to new keys inside Hydra's otherwise closed (struct) composed config.
OPEN_KEYS: dict[type, tuple[str, ...]] = {
    GenericConfig: ("annotations.tiers",),
    IemocapConfig: ("channel_overrides", "mocap_aliases", "annotations.tiers"),
}


def schema_node(cls: type) -> Any:
    """``OmegaConf.structured(cls)`` with the :data:`OPEN_KEYS` maps open to new keys.

    Examples:
        >>> node = schema_node(IemocapConfig)
        >>> from omegaconf import OmegaConf
        >>> OmegaConf.set_struct(node, True)
        >>> node.channel_overrides["Ses01M_script01_1"] = "FM"   # a new key in a struct config
        >>> dict(node.channel_overrides)
        {'Ses01M_script01_1': 'FM'}
    """
    from omegaconf import OmegaConf

    node = OmegaConf.structured(cls)
    for key in OPEN_KEYS.get(cls, ()):
        # a flag set on the child itself wins over the struct flag Hydra sets on the root
        OmegaConf.set_struct(OmegaConf.select(node, key), False)
    return node


def register_corpus_schemas() -> None:
    """Store the reader schemas in Hydra's ConfigStore as ``schema/corpus/<reader>`` (idempotent).

    ``conf/corpus/generic.yaml`` and ``conf/corpus/iemocap.yaml`` list them in their defaults.
    """
    try:
        from hydra.core.config_store import ConfigStore
    except ImportError:  # pragma: no cover - hydra-core is a dependency; readers work without it
        return
    cs = ConfigStore.instance()
    for name, cls in (("generic", GenericConfig), ("iemocap", IemocapConfig)):
        cs.store(group="schema/corpus", name=name, node=schema_node(cls))


register_corpus_schemas()
