"""The voice commands' test corpus: espeak-ng voices split into tuning and held-out ones, speaking rates, noise,
non-command sentences (near misses first), and the real people's clips in the shared folder, split by speaker.

Used by ``tests/test_voice.py`` and ``benchmarks/bench_voice.py``. Synthesis needs espeak-ng on PATH, noise needs
sox; both are only called from :func:`synthesize` and :func:`noise_bed`.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

#: espeak-ng voices (language + variant) the thresholds were tuned on.
TUNING_VOICES: tuple[str, ...] = (
    "en-us",
    "en-us+m3",
    "en-us+f2",
    "en-us+f4",
    "en-gb",
    "en-gb-x-rp+m5",
    "en-029+f1",
    "en-us-nyc+klatt",
    "en-gb-scotland+Andy",
    "en-gb-x-gbcwmd+m7",
    "en-us+Alicia",
    "en-gb-x-gbclan+f3",
)
#: Voices never used in tuning: other variants on every English accent espeak-ng has.
HELD_OUT_VOICES: tuple[str, ...] = (
    "en-us+m2",
    "en-us+f3",
    "en-gb+f5",
    "en-gb-x-rp+m4",
    "en-029+m6",
    "en-us-nyc+f4",
    "en-gb-scotland+klatt3",
    "en-gb-x-gbcwmd+Alex",
    "en-us+Mike",
    "en-gb-x-gbclan+m1",
    "en-us+steph",
    "en-gb+john",
)
#: Speaking rates, words per minute.
RATES: tuple[int, ...] = (110, 130, 150, 170, 180)
#: Noise conditions: ``clean`` or ``KIND+SNR`` with KIND a sox noise (white, pink, brown), SNR in dB against the
#: active speech.
NOISES: tuple[str, ...] = ("clean", "pink20", "white20", "brown10")

#: Sentences that use the command words (stop, start, show, mirror, switch, operator, turn, off, follow, confirm,
#: robot, mode, face, deactivate, audience, power) in other senses.
NEAR_MISSES: tuple[str, ...] = (
    "stop by the store on your way home",
    "the bus stop is around the corner",
    "we need to stop the meeting early",
    "a robot stopped working yesterday",
    "the last stop on this line is the airport",
    "nothing can stop her now",
    "there is no stop sign at that crossing",
    "i want to start a new job",
    "start the car and let it warm up",
    "what time does the show start",
    "the meeting starts at noon",
    "start again from the top",
    "we got off to a good start",
    "the race will start in ten minutes",
    "let me start with a question",
    "the show was great last night",
    "show me the way to go home",
    "can you show me your new phone",
    "the talk show is on at nine",
    "he likes to show off his car",
    "the flower show opens on friday",
    "mirror mirror on the wall",
    "the mirror is broken",
    "look in the mirror before you leave",
    "the lake was smooth as a mirror",
    "the side mirror of the car is loose",
    "please switch seats with me",
    "switch the light off in the kitchen",
    "the switch is on the wall",
    "i will switch to the other team",
    "flip the switch by the door",
    "the switchboard operator answered",
    "the operator will be with you shortly",
    "the crane operator waved at us",
    "call the operator for help",
    "turn the page please",
    "turn left at the next corner",
    "can you turn it up a little",
    "i turned off the oven already",
    "turn around and look at me",
    "it is your turn to cook",
    "turn off the television please",
    "the lights went off at midnight",
    "off we go then",
    "he fell off his bike",
    "take your shoes off at the door",
    "the game was called off",
    "follow the signs to the exit",
    "please follow the instructions",
    "i follow the news every day",
    "follow that car",
    "the dog will follow you home",
    "confirm your booking by email",
    "can you confirm the time",
    "the results confirm the idea",
    "please confirm that you are coming",
    "the robot is in the other room",
    "robots are fun to build",
    "he is reading a book about robots",
    "the robot vacuum is stuck again",
    "that was a good mode of transport",
    "the mode of the data set is three",
    "put the phone in silent mode",
    "the camera has a night mode",
    "show mode is not what i meant",
    "we met face to face for the first time",
    "let us have a face to face meeting on monday",
    "they sat face to face at the small table",
    "wash your face before you go to bed",
    "please deactivate the alarm before you come in",
    "i had to deactivate my old account",
    "the robot will deactivate itself at night",
    "the alarm was deactivated this morning",
    "the audience clapped for a long time",
    "a large audience came to the show",
    "the audience mode on this speaker is too loud",
    "power down the laptop before you leave",
)

#: Ordinary sentences and questions.
EVERYDAY: tuple[str, ...] = (
    "let us take a short break",
    "the weather is nice today",
    "could you pass the salt",
    "my phone battery is almost dead",
    "i like to walk in the park",
    "the children are playing outside",
    "she bought a new pair of shoes",
    "the train leaves at seven",
    "do you want some coffee",
    "this is the best pizza in town",
    "we went swimming in the lake",
    "the dog barked all night",
    "put the box on the table",
    "how much does this cost",
    "i forgot my keys at home",
    "the movie was too long",
    "tell me a story",
    "open the window it is hot",
    "he plays guitar in a band",
    "the stars are bright tonight",
    "my mother made dinner",
    "water the plants on monday",
    "okay sounds good to me",
    "thank you very much",
    "no i do not think so",
    "yes of course",
    "hello how are you",
    "see you tomorrow",
    "is it going to rain tomorrow",
    "where did you park the car",
    "how long does it take to get there",
    "what are we having for lunch",
    "did you see the game last night",
    "who left the door open",
    "why is the coffee cold",
    "when does the library close",
    "which bus goes to the station",
    "can i borrow your pen",
    "do you know a good dentist",
    "have you ever been to spain",
    "would you like some more tea",
    "is this seat taken",
    "how was your holiday",
    "what is the capital of france",
    "could you speak a little louder",
    "are you coming to the party",
    "where are my glasses",
    "what time is it now",
)

_WHO = (
    "my sister",
    "the teacher",
    "our neighbour",
    "a friend of mine",
    "the children",
    "my father",
    "the old man",
    "her brother",
    "the doctor",
    "everyone at work",
)
_DID = (
    "bought a red umbrella",
    "walked to the river",
    "cooked fish for dinner",
    "painted the fence",
    "lost the keys again",
    "planted some tomatoes",
    "read the paper",
    "called me back",
    "fixed the bicycle",
    "took the early train",
    "wrote a long letter",
    "baked bread this morning",
    "cleaned the windows",
    "watched the football",
    "sang in the choir",
    "found a small kitten",
    "washed the dishes",
    "opened a bakery",
    "played chess all evening",
    "visited the museum",
)
_WHEN = (
    "yesterday",
    "on sunday",
    "last week",
    "in the summer",
    "after lunch",
    "before the rain",
    "every morning",
    "at the weekend",
    "this afternoon",
    "a long time ago",
)
#: More ordinary sentences from a fixed pattern (who, did what, when): 200 of them.
GENERATED: tuple[str, ...] = tuple(
    f"{who} {did} {_WHEN[(i + j) % len(_WHEN)]}" for i, who in enumerate(_WHO) for j, did in enumerate(_DID)
)
#: All synthetic non-command sentences.
NON_COMMANDS: tuple[str, ...] = NEAR_MISSES + EVERYDAY + GENERATED
#: Said apart: phrases that are nearly a command and may be taken for it (stopping is the safe direction).
HARD_NEAR_MISSES: tuple[str, ...] = ("stop it", "robot stopped", "turn it off", "show off")


# --------------------------------------------------------------------------------------------------------------
# Real people's clips


@dataclass(frozen=True)
class Clip:
    """One real recording: ``path``, the ``word`` said, the ``speaker`` id, and ``command``: the command id it
    is (``"stop"`` for the stop clips), or ``None``."""

    path: Path
    word: str
    speaker: str
    command: str | None


def real_clips(shared: Path) -> list[Clip]:
    """The Speech Commands clips under ``shared/data/speech`` (``WORD_SPEAKER_N.wav``, top level and ``none/``),
    sorted by path; an empty list when the folder is absent. A clip of "stop" is the stop command."""
    root = Path(shared) / "data" / "speech"
    out = []
    for p in sorted(root.glob("*.wav")) + sorted((root / "none").glob("*.wav")):
        word, speaker = p.stem.split("_")[:2]
        out.append(Clip(p, word, speaker, "stop" if word == "stop" else None))
    return out


def is_held_out_speaker(speaker: str) -> bool:
    """The speaker split: about half of the speakers (by a hash of the id) are held out of tuning."""
    return hashlib.sha1(speaker.encode()).digest()[0] % 2 == 1


# --------------------------------------------------------------------------------------------------------------
# Synthesis and noise


def synthesize(text: str, voice: str, wpm: int) -> np.ndarray:
    """``text`` spoken by espeak-ng ``voice`` at ``wpm`` words per minute, int16 mono 16 kHz."""
    from kinemimic.voice import parse_wav, resample

    espeak = shutil.which("espeak-ng")
    if espeak is None:
        raise FileNotFoundError("espeak-ng is not on PATH (apt-get install espeak-ng)")
    cmd = [espeak, "-v", voice, "-s", str(int(wpm)), "--stdout", text]
    raw = subprocess.run(cmd, check=True, capture_output=True).stdout
    rate, x = parse_wav(raw, f"espeak-ng -v {voice}")
    return np.clip(np.round(resample(x, rate, 16000)), -32768, 32767).astype(np.int16)


@lru_cache(maxsize=8)
def noise_bed(kind: str, seconds: float = 20.0) -> np.ndarray:
    """``seconds`` of unit-variance sox noise (``white``, ``pink`` or ``brown``) at 16 kHz, float64."""
    sox = shutil.which("sox")
    if sox is None:
        raise FileNotFoundError("sox is not on PATH (apt-get install sox)")
    if kind not in ("white", "pink", "brown"):
        raise ValueError(f"noise {kind!r}: white, pink or brown")
    cmd = [
        sox,
        "-R",
        "-n",
        "-r",
        "16000",
        "-b",
        "16",
        "-c",
        "1",
        "-t",
        "raw",
        "-e",
        "signed-integer",
        "-",
        "synth",
        f"{seconds:g}",
        f"{kind}noise",
        "vol",
        "0.5",
    ]
    x = np.frombuffer(subprocess.run(cmd, check=True, capture_output=True).stdout, dtype="<i2").astype(np.float64)
    x -= x.mean()
    return x / x.std()


def add_noise(x: np.ndarray, condition: str, seed: int) -> np.ndarray:
    """``x`` (int16) with noise ``condition`` (``clean`` or e.g. ``pink20``: kind and SNR in dB against the power
    of the active speech), from a seed-chosen slice of the noise bed."""
    if condition == "clean":
        return x
    kind = condition.rstrip("0123456789")
    snr = float(condition[len(kind) :])
    bed = noise_bed(kind)
    start = int(np.random.default_rng(seed).integers(0, max(1, len(bed) - len(x))))
    n = np.resize(bed[start:], len(x))
    xf = x.astype(np.float64)
    power = float(np.mean(xf[np.abs(xf) > 0.02 * np.abs(xf).max()] ** 2))
    return np.clip(xf + n * np.sqrt(power / 10 ** (snr / 10)), -32768, 32767).astype(np.int16)
