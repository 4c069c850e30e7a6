"""Offline voice commands: pocketsphinx on a JSGF grammar, energy segmentation, confirmation gate.

Pieces, each usable alone:

* :class:`Recognizer` -- ``recognize(samples)`` on one utterance (int16, mono, 16 kHz) returns a
  :class:`Recognition` (command id or ``None``, confidence in [0, 1], recognised text). Pure: no audio device.
* :class:`CommandGate` -- turns recognitions into emitted command ids; a dangerous command ("off") waits for the
  confirmation phrase within a few seconds. Injectable clock.
* :class:`EnergySegmenter` -- cuts a stream of blocks into utterances by short-time energy.
* :class:`VoiceListener` -- a background thread reading the microphone (sounddevice/PortAudio) in blocks,
  segmenting, recognising and pushing command ids to a callback or a ``queue.Queue[str]``.
* :func:`read_wav` -- any PCM/float WAV to int16 mono 16 kHz; a broken file raises
  :class:`~kinemimic.errors.InputFormatError`.

Rejection (see ``docs/voice.md``): the grammar is ``<command> | <garbage>+`` where the garbage loop holds every
word of the command phrases, so an utterance that re-uses command words in another order or with extra words
decodes as garbage; the winning command must also account for all loud frames (nothing loud may hide in a
silence or noise filler), and its per-frame acoustic score, mapped to a confidence, must pass a threshold that
is stricter for ``off``, which the gate further holds until "confirm".
"""

from __future__ import annotations

import logging
import math
import queue
import re
import shutil
import struct
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from kinemimic.errors import ConfigError, InputFormatError, LinkError, MissingExtraError

log = logging.getLogger(__name__)

#: Sample rate the acoustic model expects.
SAMPLE_RATE = 16000
#: Frames per second of the decoder (10 ms frames).
FRAME_RATE = 100

#: Command id -> phrases that say it. ``confirm`` is internal: the gate consumes it and never emits it.
DEFAULT_PHRASES: dict[str, tuple[str, ...]] = {
    "stop": ("stop", "robot stop"),
    "start": ("robot begin",),
    "switch_operator": ("switch operator",),
    "off": ("robot deactivate",),
    "show_mode": ("audience mode",),
    "mirror_mode": ("face to face",),
    "confirm": ("confirm",),
}
#: Command ids the runtime acts on (everything but the confirmation phrase).
COMMAND_IDS: tuple[str, ...] = ("stop", "start", "switch_operator", "off", "show_mode", "mirror_mode")
CONFIRM = "confirm"

#: Default minimum confidence for a command, and the per-command ones that replace it: stricter for the dangerous
#: ``off`` and for ``start``, which sets the robot moving (sentences forced onto "robot begin" reach 0.04),
#: looser for ``stop`` (stopping is the safe direction), stricter for ``show_mode``: sentences forced onto
#: "audience mode" reach 0.18 on the tuning voices (one 0.46, kept out by the coverage test), where 137 of the
#: 140 real ones are above 0.25.
MIN_CONFIDENCE = 0.02
STRICT_CONFIDENCE: dict[str, float] = {"off": 0.12, "start": 0.1, "stop": 0.01, "show_mode": 0.25}

# Prior weight of the command alternative against the garbage loop (written in decimal: the JSGF parser
# does not read exponents). Tuned on synthetic speech: lower loses commands in noise to the garbage loop; 1e24 and
# more let a "turn off" (an earlier phrase for ``off``) through as show mode on the tuning voices.
_COMMAND_WEIGHT = "10000000000000000000000.0"
# Prior weight of the single-word alternative (the same scale).
_WORD_WEIGHT = "10000000000000000.0"
# Loud frames (see _loud_frames) a hypothesis may leave to silence/noise fillers before it is rejected.
_MAX_UNEXPLAINED_FRAMES = 20
# Confidence = logistic of the mean acoustic score per word frame (log base 1.0001, relative to the best
# senone of each frame): centre and width of the logistic, from the score spread of synthetic commands.
_SCORE_CENTRE = -35.0
_SCORE_WIDTH = 5.0

# The single-word alternative: frequent English words, any one of which an utterance may be instead of a
# command (not chained: chains of short words out-score every command). A real person's "yes", "three" or
# "down" is better explained as that word than as the nearest command.
COMMON_WORDS: tuple[str, ...] = tuple(
    """
    a about above after again against all almost alone along already also always am an and another any anyone
    anything are around as ask at away back bad be because been before behind being below best better between
    big bit black blue body book both bottom box boy bring brown but buy by call came can car care carry case
    change child children city clean close cold come could cut day dead did different do does done door down
    draw drink drive dry during each early eat eight end enough even evening ever every eye face fall far fast
    father feel few find fine fire first five floor fly food foot for forget four free friend from front full
    fun game gave get girl give glad go going gone good got great green ground grow guess had half hand hard has
    hat have he head hear heard hello help her here hey hi high him his hold home hot how hundred i if in inside
    into is it its just keep kind kitchen knew know last late later learn leave left less let letter life light
    like line list little live long look lot love low made make man many may maybe me mean men might mind mine
    mister money more morning most mother move much must my name near need never new next nice night nine no
    nope not nothing now number of off often oh okay old on once one only open or other our out outside over own
    page paper park part pass people pick picture place plan play please point put question quick quiet rain
    read ready real really red rest right room round run said same sat saw say school sea second see seen send
    set seven she should show side sing sir sit six sleep slow small so some something sometimes song soon sorry
    sound start stay still stop store story street sun sure table take talk tell ten than thank that the their
    them then there these they thing think this those three through time to today together told too took top
    town true try turn two under until up us use very wait walk wall want warm was watch water way we week well
    went were what when where which while white who why will window with without word work world would write
    yeah year yes yet you young your zero
    """.split()
)
# Left out of the alternatives: the words espeak-ng's commands (tuning voices) were most often taken for, each
# close in sound to a command ("still", "saw", "slow", "so", "song" to "stop"; "below" to "mirror mode", an
# earlier phrase). "hello" took 16 of the tuning voices' 288 bare "stop"s; said alone, neither it nor "so" or
# "song" is heard as stop by the tuning voices.
NEAR_COMMAND_WORDS: frozenset[str] = frozenset(
    "below still sleep fall saw full wall little slow tell plan clean blue into where until told so song hello".split()
)
# Minimum phone-loop margin (see Recognizer.recognize): the command path's acoustic score per frame minus that
# of a free phone loop on the same audio, natural log units per 10 ms frame.
MIN_MARGIN = -70.0
# Commands that must also win against every other command by this rival margin (see Recognizer.recognize):
# the command's path score decoded alone minus the best other command's, per 10 ms frame of the utterance (log
# base of the decoder). Only for the dangerous ``off``, as a safety net: it kept a bare "stop" forced onto an
# earlier phrase ("turn off") out; on the tuning voices it rejects nothing but 4 of 144 "robot deactivate".
RIVAL_MARGIN: dict[str, float] = {"off": 4.0}
# Level of the comfort noise added before decoding, in dB below the loudest 10 ms frame (see _comfort_noise).
_FLOOR_DB = -50.0

_ID_RE = re.compile(r"^[a-z][a-z0-9_]*$")
_WORD_RE = re.compile(r"^[a-z']+$")


# --------------------------------------------------------------------------------------------------------------
# Optional dependencies


def _pocketsphinx():
    """The pocketsphinx module, or MissingExtraError."""
    try:
        import pocketsphinx
    except ImportError as exc:
        raise MissingExtraError("pocketsphinx", "voice") from exc
    return pocketsphinx


def _sounddevice():
    """The sounddevice module; MissingExtraError if not installed, LinkError if PortAudio is missing."""
    try:
        import sounddevice
    except ImportError as exc:
        raise MissingExtraError("sounddevice", "voice") from exc
    except OSError as exc:  # sounddevice raises OSError when the PortAudio library itself is absent
        raise LinkError(f"audio input unavailable: {exc} (install libportaudio2)") from exc
    return sounddevice


# --------------------------------------------------------------------------------------------------------------
# Phrases and grammar


def normalize_phrases(phrases: Mapping[str, str | Iterable[str]] | None) -> dict[str, tuple[str, ...]]:
    """Validate a command-id -> phrase(s) mapping; lower-case, single spaces. ConfigError on a bad entry."""
    if phrases is None:
        return dict(DEFAULT_PHRASES)
    if not isinstance(phrases, Mapping) or not phrases:
        raise ConfigError("voice phrases: expected a non-empty mapping of command id to phrase(s)")
    out: dict[str, tuple[str, ...]] = {}
    seen: dict[str, str] = {}
    for cid, value in phrases.items():
        if not isinstance(cid, str) or not _ID_RE.match(cid):
            raise ConfigError(f"voice phrases: bad command id {cid!r} (lower-case letters, digits, _)")
        items = [value] if isinstance(value, str) else list(value)
        norm: list[str] = []
        for p in items:
            if not isinstance(p, str):
                raise ConfigError(f"voice phrases: {cid}: phrase {p!r} is not a string")
            words = p.lower().split()
            if not words or not all(_WORD_RE.match(w) for w in words):
                raise ConfigError(f"voice phrases: {cid}: bad phrase {p!r} (words of letters only)")
            text = " ".join(words)
            if text in seen and seen[text] != cid:
                raise ConfigError(f"voice phrases: {text!r} is given for both {seen[text]} and {cid}")
            seen[text] = cid
            norm.append(text)
        if not norm:
            raise ConfigError(f"voice phrases: {cid}: no phrase")
        out[cid] = tuple(dict.fromkeys(norm))
    return out


def load_phrases(path: str | Path) -> dict[str, tuple[str, ...]]:
    """Read phrases from a JSON file ``{"stop": "robot stop", "start": ["robot start", "robot go"], ...}``."""
    import json

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--phrases {path}: {exc}") from exc
    return normalize_phrases(data)


def build_jsgf(phrases: Mapping[str, Iterable[str]]) -> str:
    """The JSGF grammar: the command phrases, or a loop over every word they use (the garbage model)."""
    texts = [p for ps in phrases.values() for p in ps]
    vocab = sorted({w for p in texts for w in p.split()})
    single = [w for w in COMMON_WORDS if w not in texts and w not in NEAR_COMMAND_WORDS]
    return (
        "#JSGF V1.0;\n"
        "grammar kinemimic;\n"
        f"<command> = {' | '.join(texts)};\n"
        f"<garbage> = {' | '.join(vocab)};\n"
        f"<word> = {' | '.join(single)};\n"
        f"public <utterance> = /{_COMMAND_WEIGHT}/ <command> | /1.0/ <garbage>+ | /{_WORD_WEIGHT}/ <word>;\n"
    )


# --------------------------------------------------------------------------------------------------------------
# Recognizer


@dataclass(frozen=True)
class Recognition:
    """What one utterance was: ``command`` id (``None`` when rejected), ``confidence`` in [0, 1], ``text``.

    ``reason`` says why a candidate was rejected ("" when accepted or when nothing was said).
    """

    command: str | None
    confidence: float
    text: str
    reason: str = ""
    margin: float = math.nan


def _loud_frames(samples: np.ndarray) -> np.ndarray:
    """Boolean per 10 ms frame: energy within 35 dB of the peak and 10 dB above the quiet floor."""
    hop = SAMPLE_RATE // FRAME_RATE
    n = len(samples) // hop
    if n == 0:
        return np.zeros(0, dtype=bool)
    frames = samples[: n * hop].astype(np.float64).reshape(n, hop)
    energy = 10.0 * np.log10(np.mean(frames * frames, axis=1) + 1.0)
    threshold = max(float(energy.max()) - 35.0, float(np.percentile(energy, 10)) + 10.0)
    return energy > threshold


def _comfort_noise(samples: np.ndarray) -> np.ndarray:
    """``samples`` plus white noise 50 dB below the loudest frame (fixed seed: the same input, the same output).

    A synthetic or digitally gated utterance has exact zeros between and around the words; pocketsphinx's batch
    cepstral mean then comes from frames far quieter than any room, and the speech frames look too loud to the
    model. A microphone never delivers zeros; the floor puts the silence where a quiet room's would be and is
    far below the noise of any real recording, which it leaves unchanged in practice.
    """
    hop = SAMPLE_RATE // FRAME_RATE
    n = len(samples) // hop
    if n == 0:
        return samples
    xf = samples.astype(np.float64)
    peak = float(np.sqrt(np.mean(xf[: n * hop].reshape(n, hop) ** 2, axis=1)).max())
    noise = np.random.default_rng(0).standard_normal(len(xf)) * peak * 10.0 ** (_FLOOR_DB / 20.0)
    return np.clip(np.round(xf + noise), -32768, 32767).astype(np.int16)


class Recognizer:
    """Command recognition on one utterance with pocketsphinx's bundled en-us model.

    ``phrases``: command id -> phrase(s) (default :data:`DEFAULT_PHRASES`); every word must be in the
    pronunciation dictionary (ConfigError otherwise). ``min_confidence`` applies to all commands,
    ``strict`` replaces it per command id (default :data:`STRICT_CONFIDENCE`: ``off`` 0.12, ``start`` 0.1,
    ``stop`` 0.01, ``show_mode`` 0.25);
    ``min_margin`` is the least phone-loop margin (:data:`MIN_MARGIN`).
    ``model_dir``/``dictionary`` override the bundled acoustic model folder and dictionary.
    """

    def __init__(
        self,
        phrases: Mapping[str, str | Iterable[str]] | None = None,
        *,
        min_confidence: float = MIN_CONFIDENCE,
        min_margin: float = MIN_MARGIN,
        strict: Mapping[str, float] | None = None,
        model_dir: str | Path | None = None,
        dictionary: str | Path | None = None,
    ) -> None:
        ps = _pocketsphinx()
        self.phrases = normalize_phrases(phrases)
        if not 0.0 <= min_confidence <= 1.0:
            raise ConfigError(f"--min-confidence {min_confidence}: must be within [0, 1]")
        self.min_confidence = float(min_confidence)
        self.min_margin = float(min_margin)
        self.strict = dict(STRICT_CONFIDENCE if strict is None else strict)
        model_root = Path(ps.get_model_path()) / "en-us"
        hmm = Path(model_dir) if model_dir else model_root / "en-us"
        dic = Path(dictionary) if dictionary else model_root / "cmudict-en-us.dict"
        for what, p in (("acoustic model", hmm), ("dictionary", dic)):
            if not p.exists():
                raise ConfigError(f"voice {what} not found: {p}")
        try:
            self._decoder = ps.Decoder(
                hmm=str(hmm), dict=str(dic), lm=None, loglevel="FATAL", bestpath=False, dither=True, seed=1
            )
        except (RuntimeError, ValueError) as exc:
            raise ConfigError(f"voice: cannot load the pocketsphinx model: {exc}") from exc
        missing = sorted(
            {w for ps_ in self.phrases.values() for p in ps_ for w in p.split()}
            - {w for w in self._vocabulary() if self._decoder.lookup_word(w) is not None}
        )
        if missing:
            raise ConfigError(f"voice phrases: not in the pronunciation dictionary: {', '.join(missing)}")
        self.jsgf = build_jsgf(self.phrases)
        try:
            self._decoder.add_jsgf_string("commands", self.jsgf)
        except (RuntimeError, ValueError) as exc:  # pragma: no cover - phrases are validated above
            raise ConfigError(f"voice: grammar rejected by pocketsphinx: {exc}") from exc
        try:
            self._decoder.add_allphone_file("phones", str(model_root / "en-us-phone.lm.bin"))
        except (RuntimeError, ValueError) as exc:
            raise ConfigError(f"voice: cannot load the phone loop: {exc}") from exc
        # Per command that needs a rival margin: a grammar of its phrases alone and one of all the other phrases.
        self._rival = {c: m for c, m in RIVAL_MARGIN.items() if c in self.phrases and len(self.phrases) > 1}
        for cid in self._rival:
            others = [p for c, ps_ in self.phrases.items() if c != cid for p in ps_]
            for name, alts in ((f"only_{cid}", self.phrases[cid]), (f"rival_{cid}", others)):
                grammar = f"#JSGF V1.0;\ngrammar {name};\npublic <utterance> = {' | '.join(alts)};\n"
                self._decoder.add_jsgf_string(name, grammar)
        self._decoder.activate_search("commands")
        self._by_text = {p: cid for cid, ps_ in self.phrases.items() for p in ps_}
        self._log_base = math.log(float(self._decoder.config["logbase"]))
        self._lock = threading.Lock()

    def _vocabulary(self) -> set[str]:
        return {w for ps_ in self.phrases.values() for p in ps_ for w in p.split()}

    def threshold(self, command: str) -> float:
        """Minimum confidence for ``command``."""
        return self.strict.get(command, self.min_confidence)

    def recognize(self, samples: np.ndarray) -> Recognition:
        """Recognise one utterance: ``samples`` int16 (or float in [-1, 1]) mono at 16 kHz."""
        x = _as_int16(samples)
        if len(x) < SAMPLE_RATE // 10 or not np.any(x):
            return Recognition(None, 0.0, "", "no speech")
        loud = _loud_frames(x)
        x = _comfort_noise(x)
        with self._lock:
            hyp, segs = self._decode("commands", x)
        if hyp is None:
            return Recognition(None, 0.0, "", "no hypothesis")
        words: list[str] = []
        unexplained = 0
        score = 0.0
        word_frames = 0
        for s in segs:
            if s.word.startswith(("<", "[", "(")):  # <sil>, [NOISE], (NULL)
                if s.start_frame >= 0:
                    unexplained += int(loud[s.start_frame : s.end_frame + 1].sum())
                continue
            words.append(s.word.split("(")[0])
            score += self._ascore(s)
            word_frames += s.end_frame - s.start_frame + 1
        text = " ".join(words)
        cid = self._by_text.get(text)
        if cid is None:
            return Recognition(None, 0.0, text, "not a command")
        per_frame = score / max(word_frames, 1)
        confidence = 1.0 / (1.0 + math.exp(-(per_frame - _SCORE_CENTRE) / _SCORE_WIDTH))
        # The phone loop: the best any sequence of phones does on the same audio. A command that is really
        # there scores close to it; other speech forced onto a command scores far below.
        path = sum(self._ascore(s) for s in segs)
        with self._lock:
            _phyp, psegs = self._decode("phones", x)
        free = sum(self._ascore(s) for s in psegs)
        margin = (path - free) / max(word_frames, 1)
        rec = Recognition(cid, confidence, text, "", margin)
        if unexplained > _MAX_UNEXPLAINED_FRAMES:
            return replace(rec, command=None, reason=f"{unexplained} loud frames outside the command")
        if confidence < self.threshold(cid):
            return replace(rec, command=None, reason=f"confidence below {self.threshold(cid):.2f}")
        if margin < self.min_margin:
            return replace(rec, command=None, reason=f"phone-loop margin {margin:.1f} below {self.min_margin:g}")
        if cid in self._rival:
            # The command decoded alone against the best of all the other commands: an ``off`` that is really
            # there beats "stop" clearly; a bare "stop" forced onto ``off`` does not.
            with self._lock:
                own, _ = self._decode(f"only_{cid}", x)
                other, _ = self._decode(f"rival_{cid}", x)
            if own is None or other is not None:
                rival = -math.inf if own is None else (self._score(own) - self._score(other)) / max(len(loud), 1)
                if rival < self._rival[cid]:
                    return replace(rec, command=None, reason=f"rival margin {rival:.1f} below {self._rival[cid]:g}")
        return rec

    def _decode(self, search: str, x: np.ndarray) -> tuple[object, list]:
        d = self._decoder
        d.activate_search(search)
        d.start_utt()
        d.process_raw(x.tobytes(), full_utt=True)
        d.end_utt()
        hyp = d.hyp()
        return hyp, (list(d.seg()) if hyp is not None else [])

    def _score(self, hyp) -> float:
        """A hypothesis' path score (acoustic and grammar, log base of the decoder)."""
        return math.log(max(hyp.score, 1e-300)) / self._log_base

    def _ascore(self, seg) -> float:
        """A segment's acoustic log score (log base of the decoder)."""
        return math.log(max(seg.ascore, 1e-300)) / self._log_base


def _as_int16(samples: np.ndarray) -> np.ndarray:
    x = np.asarray(samples)
    if x.ndim != 1:
        raise ValueError(f"recognize: expected mono samples (1-D), got shape {x.shape}")
    if x.dtype == np.int16:
        return np.ascontiguousarray(x)
    if np.issubdtype(x.dtype, np.floating):
        return np.clip(np.round(x * 32767.0), -32768, 32767).astype(np.int16)
    return np.clip(x, -32768, 32767).astype(np.int16)


# --------------------------------------------------------------------------------------------------------------
# Confirmation gate


class CommandGate:
    """Turns recognitions into emitted command ids; commands in ``confirm`` wait for the confirmation phrase.

    ``feed(recognition)`` returns the command id to act on now, or ``None``. A command needing confirmation
    (default ``off``) is held as :attr:`pending`; the confirmation (command id ``confirm``) within ``window``
    seconds emits it. Any other command cancels the pending one and is emitted at once (so "robot stop"
    always gets through); a confirmation with nothing pending is ignored.
    """

    def __init__(
        self,
        confirm: Iterable[str] = ("off",),
        *,
        window: float = 5.0,
        confirm_id: str = CONFIRM,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if window <= 0:
            raise ConfigError(f"confirmation window {window}: must be > 0 seconds")
        self.needs_confirmation = frozenset(confirm)
        self.window = float(window)
        self.confirm_id = confirm_id
        self._clock = clock
        self._pending: tuple[str, float] | None = None

    @property
    def pending(self) -> str | None:
        """The command waiting for confirmation, or None (also once the window has passed)."""
        if self._pending is not None and self._clock() - self._pending[1] > self.window:
            self._pending = None
        return self._pending[0] if self._pending else None

    def feed(self, item: Recognition | str | None) -> str | None:
        """One recognition (or command id) in; the command id to emit now, or None."""
        cid = item.command if isinstance(item, Recognition) else item
        if cid is None:
            return None
        held = self.pending
        if cid == self.confirm_id:
            self._pending = None
            return held
        self._pending = None
        if cid in self.needs_confirmation:
            self._pending = (cid, self._clock())
            return None
        return cid


# --------------------------------------------------------------------------------------------------------------
# Energy segmentation


class EnergySegmenter:
    """Cuts a stream of int16 blocks into utterances by short-time energy against an adaptive noise floor.

    Speech starts when ``start_frames`` consecutive 10 ms frames are ``start_db`` above the floor and ends after
    ``hangover`` seconds below ``stop_db`` above it. Each utterance keeps ``preroll`` seconds before its start;
    one longer than ``max_seconds`` is cut there; one with less than ``min_seconds`` of speech is dropped.
    """

    def __init__(
        self,
        samplerate: int = SAMPLE_RATE,
        *,
        start_db: float = 12.0,
        stop_db: float = 7.0,
        start_frames: int = 3,
        hangover: float = 0.35,
        preroll: float = 0.15,
        min_seconds: float = 0.15,
        max_seconds: float = 6.0,
        floor_db: float = 30.0,
    ) -> None:
        self.samplerate = int(samplerate)
        self.hop = max(1, self.samplerate // FRAME_RATE)
        self.start_db, self.stop_db = start_db, stop_db
        self.start_frames = start_frames
        self.hangover_frames = max(1, round(hangover * FRAME_RATE))
        self.preroll_frames = round(preroll * FRAME_RATE)
        self.min_frames = round(min_seconds * FRAME_RATE)
        self.max_frames = round(max_seconds * FRAME_RATE)
        self.min_floor = floor_db
        self.floor: float | None = None
        self._rest = np.zeros(0, dtype=np.int16)
        self._history: list[np.ndarray] = []  # recent quiet frames (pre-roll)
        self._speech: list[np.ndarray] = []
        self._in_speech = False
        self._loud_run = 0
        self._quiet_run = 0
        self._speech_frames = 0

    def feed(self, block: np.ndarray) -> list[np.ndarray]:
        """Add samples; return the utterances completed by them (int16 arrays at ``samplerate``)."""
        x = np.concatenate([self._rest, _as_int16(np.asarray(block).reshape(-1))])
        n = len(x) // self.hop
        self._rest = x[n * self.hop :]
        out: list[np.ndarray] = []
        for i in range(n):
            frame = x[i * self.hop : (i + 1) * self.hop]
            seg = self._frame(frame)
            if seg is not None:
                out.append(seg)
        return out

    def flush(self) -> list[np.ndarray]:
        """End of stream: the utterance in progress, if long enough."""
        seg = self._finish() if self._in_speech else None
        return [seg] if seg is not None else []

    def _frame(self, frame: np.ndarray) -> np.ndarray | None:
        f = frame.astype(np.float64)
        e = 10.0 * math.log10(float(np.mean(f * f)) + 1.0)
        if self.floor is None:
            self.floor = max(e, self.min_floor)
        floor = self.floor
        if not self._in_speech:
            self._history.append(frame)
            if len(self._history) > self.preroll_frames + self.start_frames:
                self._history.pop(0)
            if e > floor + self.start_db:
                self._loud_run += 1
                if self._loud_run >= self.start_frames:
                    self._in_speech = True
                    self._speech = list(self._history)
                    self._history = []
                    self._quiet_run = 0
                    self._speech_frames = self._loud_run
            else:
                self._loud_run = 0
                # the floor follows quiet frames: quickly down, slowly up
                rate = 0.3 if e < floor else 0.02
                self.floor = max(self.min_floor, floor + rate * (e - floor))
            return None
        self._speech.append(frame)
        if e > floor + self.stop_db:
            self._quiet_run = 0
            self._speech_frames += 1
        else:
            self._quiet_run += 1
        if self._quiet_run >= self.hangover_frames or len(self._speech) >= self.max_frames:
            return self._finish()
        return None

    def _finish(self) -> np.ndarray | None:
        seg = np.concatenate(self._speech) if self._speech else np.zeros(0, dtype=np.int16)
        enough = self._speech_frames >= self.min_frames
        self._speech, self._in_speech, self._loud_run, self._quiet_run = [], False, 0, 0
        self._speech_frames = 0
        return seg if enough else None


# --------------------------------------------------------------------------------------------------------------
# Microphone listener


class VoiceListener:
    """Listens on the microphone in a background thread and pushes command ids to ``sink``.

    ``sink``: a callable taking the command id, or a ``queue.Queue[str]``. ``recognizer``/``gate``/``segmenter``
    default to new ones. ``device``: a sounddevice device (index or name; None = default input).
    ``on_recognition`` (optional) sees every :class:`Recognition`, accepted or not (for UI feedback such as
    "say confirm"). ``stream_factory(samplerate, blocksize, device)`` replaces sounddevice's InputStream (tests).
    """

    def __init__(
        self,
        sink: Callable[[str], object] | queue.Queue,
        *,
        recognizer: Recognizer | None = None,
        gate: CommandGate | None = None,
        segmenter: EnergySegmenter | None = None,
        device: int | str | None = None,
        block_seconds: float = 0.1,
        on_recognition: Callable[[Recognition], object] | None = None,
        stream_factory: Callable[[int, int, int | str | None], object] | None = None,
    ) -> None:
        if isinstance(sink, queue.Queue) or (not callable(sink) and callable(getattr(sink, "put", None))):
            self._emit: Callable[[str], object] = sink.put
        elif callable(sink):
            self._emit = sink
        else:
            raise ConfigError("VoiceListener: sink must be a callable or a queue.Queue")
        self.recognizer = recognizer
        self.gate = gate if gate is not None else CommandGate()
        self.segmenter = segmenter
        self.device = device
        self.block_seconds = float(block_seconds)
        self.on_recognition = on_recognition
        self._stream_factory = stream_factory
        self._stream = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.samplerate = SAMPLE_RATE
        self.error: BaseException | None = None

    @property
    def running(self) -> bool:
        """True while the reader thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Open the input stream and start the reader thread. LinkError when no input device can be opened."""
        if self.running:
            return
        if self.recognizer is None:
            self.recognizer = Recognizer()
        self._stop.clear()
        self.error = None
        self._stream = self._open()
        if self.segmenter is None or self.segmenter.samplerate != self.samplerate:
            self.segmenter = EnergySegmenter(self.samplerate)
        self._thread = threading.Thread(target=self._run, name="kinemimic-voice", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread and close the stream (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        stream, self._stream = self._stream, None
        if stream is not None:
            for name in ("stop", "close"):
                try:
                    getattr(stream, name, lambda: None)()
                except Exception:  # closing a dead stream must not mask the reason it died
                    log.debug("voice: %s failed on the input stream", name, exc_info=True)

    def close(self) -> None:
        """Same as :meth:`stop` (the runtime closes what it started)."""
        self.stop()

    def __enter__(self) -> VoiceListener:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def process_block(self, block: np.ndarray) -> list[str]:
        """Feed one block of samples (at :attr:`samplerate`); returns and emits the command ids it completed."""
        assert self.segmenter is not None and self.recognizer is not None
        return self._handle(self.segmenter.feed(block))

    def _handle(self, segments: list[np.ndarray]) -> list[str]:
        emitted: list[str] = []
        for seg in segments:
            if self.samplerate != SAMPLE_RATE:
                seg = resample(seg, self.samplerate, SAMPLE_RATE)
            rec = self.recognizer.recognize(seg)  # type: ignore[union-attr]
            cid = self.gate.feed(rec)
            if self.on_recognition is not None:  # after the gate: it may ask for the confirmation
                self.on_recognition(rec)
            if cid is not None:
                emitted.append(cid)
                self._emit(cid)
        return emitted

    def _open(self):
        block = max(1, round(self.block_seconds * SAMPLE_RATE))
        if self._stream_factory is not None:
            stream = self._stream_factory(SAMPLE_RATE, block, self.device)
            self.samplerate = int(getattr(stream, "samplerate", SAMPLE_RATE))
            return stream
        sd = _sounddevice()
        try:
            info = sd.query_devices(self.device, kind="input")
        except (ValueError, sd.PortAudioError) as exc:
            which = "default input" if self.device is None else f"input {self.device!r}"
            raise LinkError(f"no audio {which} device: {_one_line(exc)}") from exc
        rate = SAMPLE_RATE
        try:
            sd.check_input_settings(device=self.device, channels=1, dtype="int16", samplerate=rate)
        except (ValueError, sd.PortAudioError):
            rate = int(info.get("default_samplerate") or SAMPLE_RATE)
        try:
            stream = sd.InputStream(
                samplerate=rate,
                blocksize=max(1, round(self.block_seconds * rate)),
                device=self.device,
                channels=1,
                dtype="int16",
            )
            stream.start()
        except (ValueError, sd.PortAudioError) as exc:
            raise LinkError(f"cannot open audio input {info.get('name', self.device)!r}: {_one_line(exc)}") from exc
        self.samplerate = rate
        return stream

    def _run(self) -> None:
        stream = self._stream
        block = max(1, round(self.block_seconds * self.samplerate))
        try:
            while not self._stop.is_set():
                data, _overflowed = stream.read(block)  # type: ignore[union-attr]
                x = np.asarray(data)
                if x.size == 0:  # end of a finite (test) stream
                    break
                if x.ndim == 2:
                    x = x.mean(axis=1) if x.dtype.kind == "f" else x[:, 0]
                self.process_block(x)
            self._handle(self.segmenter.flush())  # type: ignore[union-attr]
        except Exception as exc:  # the thread must not die silently: keep the reason for the runtime
            self.error = exc
            log.error("voice listener stopped: %s", _one_line(exc))


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


# --------------------------------------------------------------------------------------------------------------
# WAV input


def read_wav(path: str | Path) -> np.ndarray:
    """A WAV file (PCM 8/16/24/32-bit or IEEE float, any rate, any channels) as int16 mono 16 kHz.

    InputFormatError(path, None, reason) when the file is missing, not RIFF/WAVE, or malformed.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputFormatError(p, None, f"cannot read: {exc.strerror or exc}") from exc
    rate, x = parse_wav(raw, p)
    if x.ndim == 2:
        x = x.mean(axis=1)
    if rate != SAMPLE_RATE:
        x = resample(x, rate, SAMPLE_RATE)
    return np.clip(np.round(x), -32768, 32767).astype(np.int16)


def parse_wav(raw: bytes, path: str | Path = "<bytes>") -> tuple[int, np.ndarray]:
    """(sample rate, float64 samples scaled to the int16 range, shape (n,) or (n, channels))."""

    def bad(reason: str) -> InputFormatError:
        return InputFormatError(path, None, reason)

    if len(raw) < 12 or raw[:4] != b"RIFF" or raw[8:12] != b"WAVE":
        raise bad("not a WAV file (no RIFF/WAVE header)")
    pos, fmt, data = 12, None, None
    while pos + 8 <= len(raw):
        cid, size = raw[pos : pos + 4], struct.unpack_from("<I", raw, pos + 4)[0]
        body = raw[pos + 8 : pos + 8 + size]
        if cid == b"fmt ":
            if len(body) < 16:
                raise bad("fmt chunk too short")
            fmt = struct.unpack_from("<HHIIHH", body, 0)
            if fmt[0] == 0xFFFE and len(body) >= 26:  # WAVE_FORMAT_EXTENSIBLE: real format in the sub-GUID
                fmt = (struct.unpack_from("<H", body, 24)[0], *fmt[1:])
        elif cid == b"data":
            data = body  # a truncated data chunk keeps what is there (common for streamed recordings)
        pos += 8 + size + (size & 1)
    if fmt is None:
        raise bad("no fmt chunk")
    if data is None:
        raise bad("no data chunk")
    tag, channels, rate, _byte_rate, align, bits = fmt
    if channels < 1 or rate < 1000 or rate > 384000:
        raise bad(f"implausible format: {channels} channels at {rate} Hz")
    width = bits // 8
    if width < 1 or align != width * channels:
        raise bad(f"unsupported sample layout: {bits} bits, block align {align}")
    n = len(data) // align
    if n == 0:
        raise bad("no audio samples")
    buf = data[: n * align]
    if tag == 1 and width == 1:
        x = (np.frombuffer(buf, dtype=np.uint8).astype(np.float64) - 128.0) * 256.0
    elif tag == 1 and width == 2:
        x = np.frombuffer(buf, dtype="<i2").astype(np.float64)
    elif tag == 1 and width == 3:
        b = np.frombuffer(buf, dtype=np.uint8).reshape(-1, 3).astype(np.int32)
        v = b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16)
        x = (np.where(v >= 1 << 23, v - (1 << 24), v)).astype(np.float64) / 256.0
    elif tag == 1 and width == 4:
        x = np.frombuffer(buf, dtype="<i4").astype(np.float64) / 65536.0
    elif tag == 3 and width in (4, 8):
        x = np.frombuffer(buf, dtype="<f4" if width == 4 else "<f8").astype(np.float64) * 32767.0
        if not np.all(np.isfinite(x)):
            raise bad("non-finite float samples")
    else:
        raise bad(f"unsupported encoding: format tag {tag}, {bits} bits (PCM or IEEE float only)")
    x = x.reshape(n, channels)
    return rate, (x[:, 0] if channels == 1 else x)


def resample(x: np.ndarray, rate_in: int, rate_out: int) -> np.ndarray:
    """Resample 1-D samples: scipy's polyphase filter if installed, else sox if on PATH, else linear."""
    if rate_in == rate_out:
        return np.asarray(x)
    xf = np.asarray(x, dtype=np.float64)
    try:
        from scipy.signal import resample_poly
    except ImportError:
        resample_poly = None
    if resample_poly is not None:
        g = math.gcd(int(rate_in), int(rate_out))
        return resample_poly(xf, rate_out // g, rate_in // g)
    sox = shutil.which("sox")
    if sox is not None:
        return _sox_resample(sox, xf, rate_in, rate_out)
    n_out = round(len(xf) * rate_out / rate_in)
    return np.interp(np.arange(n_out) * (rate_in / rate_out), np.arange(len(xf)), xf)


def _sox_resample(sox: str, x: np.ndarray, rate_in: int, rate_out: int) -> np.ndarray:
    pcm = np.clip(np.round(x), -32768, 32767).astype("<i2").tobytes()
    fmt = ["-t", "raw", "-e", "signed-integer", "-b", "16", "-c", "1", "-L"]
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "in.raw", Path(tmp) / "out.raw"
        src.write_bytes(pcm)
        subprocess.run([sox, *fmt, "-r", str(rate_in), str(src), *fmt, "-r", str(rate_out), str(dst)], check=True)
        return np.frombuffer(dst.read_bytes(), dtype="<i2").astype(np.float64)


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
