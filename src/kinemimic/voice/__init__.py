"""Spoken commands: pocketsphinx on a fixed grammar (:mod:`.recognizer`), and the synthetic test corpus
(:mod:`.corpus`)."""

from kinemimic.voice.recognizer import (
    COMMAND_IDS,
    CONFIRM,
    DEFAULT_PHRASES,
    CommandGate,
    EnergySegmenter,
    Recognition,
    Recognizer,
    VoiceListener,
    build_jsgf,
    load_phrases,
    normalize_phrases,
    parse_wav,
    read_wav,
    resample,
)

__all__ = [
    "COMMAND_IDS",
    "CONFIRM",
    "DEFAULT_PHRASES",
    "CommandGate",
    "EnergySegmenter",
    "Recognition",
    "Recognizer",
    "VoiceListener",
    "build_jsgf",
    "load_phrases",
    "normalize_phrases",
    "parse_wav",
    "read_wav",
    "resample",
]
