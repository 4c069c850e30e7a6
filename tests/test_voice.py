"""Voice commands: WAV input, gate, segmenter, CLI, and, on a held-out share of the corpus, the confusion matrix
and false triggers on synthetic sentences and real people's clips.

The speech tests synthesize their audio with espeak-ng in voices held out of tuning, add sox noise
(``kinemimic.voice.corpus``; skipped when espeak-ng or sox is not on PATH) and decode everything in this
process; the real clips come from the shared folder (skipped where it is absent).
"""

from __future__ import annotations

import json
import queue
import shutil
import struct
import sys
import wave
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from kinemimic.errors import ConfigError, InputFormatError, LinkError, MissingExtraError
from kinemimic.voice import corpus as vc

pytest.importorskip("pocketsphinx", reason="pocketsphinx (kinemimic[voice]) is not installed")

from kinemimic import voice  # noqa: E402
from kinemimic.cli import main  # noqa: E402

ESPEAK = shutil.which("espeak-ng")
needs_espeak = pytest.mark.skipif(ESPEAK is None, reason="espeak-ng is not on PATH (apt-get install espeak-ng)")

#: The test's share of the held-out corpus: voices never used in tuning, a rate and a noise condition each.
TEST_VOICES = vc.HELD_OUT_VOICES[::3]
TEST_SENTENCES = vc.NEAR_MISSES[::2] + vc.EVERYDAY[::6] + vc.GENERATED[::40]
#: Share of the test's command utterances that must be recognised.
MIN_RECOGNISED = 0.6


# ----------------------------------------------------------------------------------------------------------
# helpers


def write_wav(path: Path, samples: np.ndarray, rate: int = 16000, channels: int = 1, width: int = 2) -> Path:
    """A PCM WAV with the stdlib writer; ``samples`` int16-range floats, shape (n,) or (n, channels)."""
    x = np.asarray(samples, dtype=np.float64).reshape(-1, channels)
    if width == 1:
        data = (np.clip(x / 256.0 + 128.0, 0, 255)).astype(np.uint8).tobytes()
    else:
        data = np.clip(x, -32768, 32767).astype("<i2").tobytes()
    with wave.open(str(path), "wb") as w:
        w.setnchannels(channels)
        w.setsampwidth(width)
        w.setframerate(rate)
        w.writeframes(data)
    return path


def float_wav(path: Path, samples: np.ndarray, rate: int) -> Path:
    """An IEEE-float (format 3) mono WAV, which the stdlib cannot write."""
    data = np.asarray(samples, dtype="<f4").tobytes()
    fmt = struct.pack("<HHIIHH", 3, 1, rate, rate * 4, 4, 32)
    body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt + b"data" + struct.pack("<I", len(data)) + data
    path.write_bytes(b"RIFF" + struct.pack("<I", len(body)) + body)
    return path


def synthesize(text: str, voice_name: str, wpm: int, out: Path | None = None) -> np.ndarray:
    return vc.synthesize(text, voice_name, wpm)


class SpeechCorpus:
    """A held-out share of the corpus, synthesized once per session: every spoken form of every command in
    each test voice (rates and noise conditions by turns), and the test sentences."""

    def __init__(self) -> None:
        self.commands: list[tuple[str, str, str, int, str, np.ndarray]] = []  # (id, phrase, voice, wpm, cond, x)
        self.others: list[tuple[str, str, int, str, np.ndarray]] = []  # (sentence, voice, wpm, cond, x)
        jobs = []
        for cid, phrases in voice.DEFAULT_PHRASES.items():
            for phrase in phrases:
                for v in TEST_VOICES:
                    jobs.append(("cmd", cid, phrase, v))
        for i, sentence in enumerate(TEST_SENTENCES):
            jobs.append(("non", "", sentence, TEST_VOICES[i % len(TEST_VOICES)]))

        def make(k: int):
            kind, cid, text, v = jobs[k]
            wpm, cond = vc.RATES[k % len(vc.RATES)], vc.NOISES[k % len(vc.NOISES)]
            return kind, cid, text, v, wpm, cond, vc.add_noise(vc.synthesize(text, v, wpm), cond, seed=k)

        with ThreadPoolExecutor(max_workers=2) as pool:
            for kind, cid, text, v, wpm, cond, x in pool.map(make, range(len(jobs))):
                if kind == "cmd":
                    self.commands.append((cid, text, v, wpm, cond, x))
                else:
                    self.others.append((text, v, wpm, cond, x))


@pytest.fixture(scope="session")
def recognizer() -> voice.Recognizer:
    return voice.Recognizer()


@pytest.fixture(scope="session")
def corpus() -> SpeechCorpus:
    if ESPEAK is None or shutil.which("sox") is None:
        pytest.skip("espeak-ng or sox is not on PATH (apt-get install espeak-ng sox)")
    return SpeechCorpus()


@pytest.fixture(scope="session")
def held_out_clips(shared: Path) -> list[vc.Clip]:
    """The real people's clips of the held-out speakers: every stop clip and a sample of the others."""
    clips = [c for c in vc.real_clips(shared) if vc.is_held_out_speaker(c.speaker)]
    if not clips:
        pytest.skip("no speech clips in the shared folder")
    stops = [c for c in clips if c.command == "stop"]
    others = [c for c in clips if c.command is None]
    return stops + others[::4]


# ----------------------------------------------------------------------------------------------------------
# WAV input


def test_read_wav_pcm16_mono_16k(tmp_path: Path) -> None:
    x = (np.sin(np.arange(16000) * 0.05) * 10000).astype(np.int16)
    y = voice.read_wav(write_wav(tmp_path / "a.wav", x))
    assert y.dtype == np.int16 and np.array_equal(x, y)


def test_read_wav_stereo_44k_is_mixed_and_resampled(tmp_path: Path) -> None:
    t = np.arange(44100) / 44100
    left, right = 8000 * np.sin(2 * np.pi * 440 * t), 4000 * np.sin(2 * np.pi * 440 * t)
    y = voice.read_wav(write_wav(tmp_path / "s.wav", np.stack([left, right], axis=1), rate=44100, channels=2))
    assert y.dtype == np.int16 and abs(len(y) - 16000) <= 1
    assert 5500 < np.abs(y[1000:-1000]).max() < 6500  # the mean of the channels
    spectrum = np.abs(np.fft.rfft(y.astype(float)))
    assert abs(np.argmax(spectrum) * 16000 / len(y) - 440) < 3  # same pitch after resampling


def test_read_wav_8bit_and_float(tmp_path: Path) -> None:
    x = 12000 * np.sin(np.arange(8000) * 0.1)
    y8 = voice.read_wav(write_wav(tmp_path / "b.wav", x, rate=8000, width=1))
    assert abs(len(y8) - 16000) <= 1 and 10000 < np.abs(y8).max() < 14000
    yf = voice.read_wav(float_wav(tmp_path / "f.wav", x / 32767, 16000))
    assert np.allclose(yf, x, atol=2)


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (b"", "not a WAV"),
        (b"hello, this is text and not audio at all", "not a WAV"),
        (b"RIFF\x04\x00\x00\x00WAVE", "no fmt chunk"),
        (
            b"RIFF\x1c\x00\x00\x00WAVEfmt \x10\x00\x00\x00\x01\x00\x01\x00\x80>\x00\x00\x00}\x00\x00\x02\x00\x10\x00",
            "no data chunk",
        ),
    ],
)
def test_read_wav_malformed(tmp_path: Path, content: bytes, reason: str) -> None:
    p = tmp_path / "bad.wav"
    p.write_bytes(content)
    with pytest.raises(InputFormatError) as info:
        voice.read_wav(p)
    assert info.value.line is None and reason in info.value.reason and info.value.path == str(p)


def test_read_wav_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputFormatError):
        voice.read_wav(tmp_path / "nope.wav")


def test_resample_linear_fallback_keeps_length(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "scipy.signal", None)
    monkeypatch.setattr(shutil, "which", lambda name: None)
    y = voice.resample(np.ones(22050), 22050, 16000)
    assert len(y) == 16000 and np.allclose(y, 1.0)


# ----------------------------------------------------------------------------------------------------------
# phrases, grammar, recognizer basics


def test_grammar_has_commands_and_garbage_loop() -> None:
    g = voice.build_jsgf(voice.DEFAULT_PHRASES)
    assert g.startswith("#JSGF V1.0;")
    assert (
        "<command> = stop | robot stop | robot begin | switch operator | robot deactivate | audience mode"
        " | face to face | confirm;" in g
    )
    assert "<garbage>+" in g and "public <utterance>" in g
    words = g.split("<word> = ")[1].split(";")[0].split(" | ")
    assert "yes" in words and "stop" not in words  # a single common word is an alternative, never a command


def test_phrases_validation() -> None:
    assert voice.normalize_phrases({"stop": "Robot  STOP"}) == {"stop": ("robot stop",)}
    with pytest.raises(ConfigError, match="both"):
        voice.normalize_phrases({"stop": "robot stop", "start": ["robot stop"]})
    with pytest.raises(ConfigError, match="bad command id"):
        voice.normalize_phrases({"Bad Id": "robot stop"})
    with pytest.raises(ConfigError, match="bad phrase"):
        voice.normalize_phrases({"stop": "robot 42"})
    with pytest.raises(ConfigError, match="not in the pronunciation dictionary: zzyzxq"):
        voice.Recognizer({"stop": "robot zzyzxq"})


def test_load_phrases(tmp_path: Path) -> None:
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"stop": ["halt robot", "robot stop"], "confirm": "confirm"}))
    assert voice.load_phrases(p) == {"stop": ("halt robot", "robot stop"), "confirm": ("confirm",)}
    p.write_text("{not json")
    with pytest.raises(ConfigError, match="--phrases"):
        voice.load_phrases(p)


def test_recognizer_silence_and_noise(recognizer: voice.Recognizer) -> None:
    assert recognizer.recognize(np.zeros(16000, dtype=np.int16)).command is None
    rng = np.random.default_rng(0)
    assert recognizer.recognize((rng.standard_normal(16000) * 3000).astype(np.int16)).command is None
    with pytest.raises(ValueError, match="mono"):
        recognizer.recognize(np.zeros((100, 2), dtype=np.int16))


def test_comfort_noise_fills_digital_silence_only() -> None:
    from kinemimic.voice.recognizer import _comfort_noise

    rng = np.random.default_rng(1)
    speech = (rng.standard_normal(8000) * 3000).astype(np.int16)
    x = np.concatenate([np.zeros(4000, np.int16), speech, np.zeros(4000, np.int16)])
    y = _comfort_noise(x)
    assert y.dtype == np.int16 and y.shape == x.shape
    assert np.array_equal(y, _comfort_noise(x))  # deterministic: the same utterance decodes the same way
    quiet = y[:4000].astype(np.float64)
    level = 20 * np.log10(np.sqrt(np.mean(quiet**2)) / 3000.0)
    assert -53.0 < level < -47.0  # the silence is now a quiet room's, 50 dB below the speech
    diff = (y[4000:12000].astype(np.float64) - speech) / 3000.0
    assert np.sqrt(np.mean(diff**2)) < 0.01  # the speech itself is left alone
    assert np.array_equal(_comfort_noise(np.zeros(50, np.int16)), np.zeros(50, np.int16))


def test_thresholds_order_by_danger(recognizer: voice.Recognizer) -> None:
    # stopping is the safe direction; "off" and "start" (the robot moves) the dangerous ones; sentences forced
    # onto "audience mode" come close to it
    t = recognizer.threshold
    assert t("stop") <= t("mirror_mode") == recognizer.min_confidence < t("start") <= t("off") < t("show_mode")
    assert voice.Recognizer(strict={}).threshold("off") == voice.recognizer.MIN_CONFIDENCE


@needs_espeak
def test_off_must_beat_every_other_command(monkeypatch: pytest.MonkeyPatch, recognizer: voice.Recognizer) -> None:
    x = vc.synthesize("robot deactivate", "en-us", 150)  # a tuning voice
    assert recognizer.recognize(x).command == "off"
    monkeypatch.setattr(voice.recognizer, "RIVAL_MARGIN", {"off": 1e9})
    r = voice.Recognizer().recognize(x)
    assert r.command is None and r.text == "robot deactivate" and r.reason.startswith("rival margin")


def test_missing_pocketsphinx_is_missing_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pocketsphinx", None)
    with pytest.raises(MissingExtraError) as info:
        voice.Recognizer()
    assert info.value.module == "pocketsphinx" and info.value.extra == "voice"


def test_missing_sounddevice_is_missing_extra(monkeypatch: pytest.MonkeyPatch, recognizer) -> None:
    monkeypatch.setitem(sys.modules, "sounddevice", None)
    with pytest.raises(MissingExtraError) as info:
        voice.VoiceListener(queue.Queue(), recognizer=recognizer).start()
    assert info.value.module == "sounddevice"


class _FakePortAudioError(Exception):
    pass


class _NoDevices:
    """A sounddevice stand-in on a machine without any input device."""

    PortAudioError = _FakePortAudioError

    @staticmethod
    def query_devices(device=None, kind=None):
        raise _FakePortAudioError("Error querying device -1")


def test_no_input_device_is_one_line_link_error(monkeypatch: pytest.MonkeyPatch, recognizer) -> None:
    monkeypatch.setitem(sys.modules, "sounddevice", _NoDevices)
    listener = voice.VoiceListener(queue.Queue(), recognizer=recognizer)
    with pytest.raises(LinkError) as info:
        listener.start()
    assert "no audio default input device" in str(info.value) and "\n" not in str(info.value)
    assert not listener.running


# ----------------------------------------------------------------------------------------------------------
# gate and segmenter


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_gate_off_needs_confirmation_within_window() -> None:
    clock = FakeClock()
    gate = voice.CommandGate(window=5.0, clock=clock)
    assert gate.feed("stop") == "stop"
    assert gate.feed(voice.Recognition(None, 0.0, "stop mode", "not a command")) is None
    assert gate.feed("off") is None and gate.pending == "off"
    clock.t += 4.0
    assert gate.feed("confirm") == "off" and gate.pending is None
    assert gate.feed("confirm") is None  # nothing pending
    assert gate.feed("off") is None
    clock.t += 5.5
    assert gate.pending is None and gate.feed("confirm") is None  # too late
    assert gate.feed("off") is None
    assert gate.feed("stop") == "stop" and gate.pending is None  # another command cancels
    assert gate.feed("confirm") is None


def test_segmenter_cuts_bursts() -> None:
    rate = 16000
    rng = np.random.default_rng(1)
    quiet = lambda s: (rng.standard_normal(int(s * rate)) * 30).astype(np.int16)  # noqa: E731
    tone = lambda s: (np.sin(np.arange(int(s * rate)) * 0.2) * 8000).astype(np.int16)  # noqa: E731
    stream = np.concatenate([quiet(0.5), tone(0.6), quiet(0.8), tone(0.05), quiet(0.8), tone(1.0), quiet(0.2)])
    seg = voice.EnergySegmenter(rate)
    out = []
    for i in range(0, len(stream), 1600):
        out += seg.feed(stream[i : i + 1600])
    out += seg.flush()
    lengths = [len(u) / rate for u in out]
    assert len(out) == 2, lengths  # the 50 ms click is dropped; the last burst is flushed
    assert 0.6 < lengths[0] < 1.2 and 1.0 < lengths[1] < 1.5


def test_segmenter_cuts_overlong_utterances() -> None:
    seg = voice.EnergySegmenter(16000, max_seconds=1.0)
    lead_in = np.zeros(8000, dtype=np.int16)  # the noise floor is learnt from the quiet start
    out = seg.feed(np.concatenate([lead_in, (np.sin(np.arange(16000 * 3) * 0.2) * 8000).astype(np.int16)]))
    assert len(out) >= 2 and all(len(u) <= 16000 + 160 for u in out)


# ----------------------------------------------------------------------------------------------------------
# CLI


def test_cli_json_and_bad_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tone = write_wav(tmp_path / "tone.wav", np.sin(np.arange(16000) * 0.3) * 8000, rate=22050)
    assert main(["voice", str(tone), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == {"results": [{"file": str(tone), "command": None, "confidence": out["results"][0]["confidence"]}]}
    bad = tmp_path / "bad.wav"
    bad.write_text("not audio")
    assert main(["voice", str(tone), str(bad), "--json"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "bad.wav" in cap.err


def test_cli_bad_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tone = write_wav(tmp_path / "t.wav", np.zeros(1600))
    assert main(["voice", str(tone), "--min-confidence", "2"]) == 2
    assert "--min-confidence" in capsys.readouterr().err
    assert main(["voice", "--json"]) == 2


# ----------------------------------------------------------------------------------------------------------
# synthesized speech: accuracy and false triggers


def test_cli_list_phrases(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["voice", "--list-phrases", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)["commands"]
    assert got == {cid: list(ps) for cid, ps in voice.DEFAULT_PHRASES.items()}
    assert "stop" in got["stop"] and not any("start" in p for p in got["start"])
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"stop": ["halt robot"], "confirm": "confirm"}))
    assert main(["voice", "--list-phrases", "--json", "--phrases", str(f)]) == 0
    assert json.loads(capsys.readouterr().out) == {"commands": {"stop": ["halt robot"], "confirm": ["confirm"]}}


@pytest.mark.slow
@needs_espeak
def test_confusion_matrix_on_held_out_voices(corpus: SpeechCorpus, recognizer: voice.Recognizer) -> None:
    ids = list(voice.DEFAULT_PHRASES)
    matrix = {a: dict.fromkeys([*ids, None], 0) for a in ids}
    misses = []
    for cid, phrase, v, wpm, cond, x in corpus.commands:
        r = recognizer.recognize(x)
        matrix[cid][r.command] += 1
        if r.command != cid:
            misses.append(f"{phrase!r} {v} {wpm} {cond} -> {r.command} ({r.text!r}, {r.reason})")
    print("\n" + "\n".join(f"{a:16s} " + " ".join(f"{matrix[a][b]:3d}" for b in [*ids, None]) for a in ids))
    off_diagonal = {(a, b): n for a in ids for b, n in matrix[a].items() if b not in (a, None) and n}
    assert off_diagonal == {}, misses
    n = len(corpus.commands)
    assert n == sum(len(ps) for ps in voice.DEFAULT_PHRASES.values()) * len(TEST_VOICES)
    assert sum(matrix[a][a] for a in ids) >= MIN_RECOGNISED * n, misses


@pytest.mark.slow
@needs_espeak
def test_no_trigger_on_synthetic_sentences(corpus: SpeechCorpus, recognizer: voice.Recognizer) -> None:
    assert len(vc.NON_COMMANDS) >= 300 and len(set(vc.NON_COMMANDS)) == len(vc.NON_COMMANDS)
    words = ("stop", "start", "mirror", "show", "switch", "face", "deactivate", "audience")
    assert all(any(w in s.split() for s in vc.NEAR_MISSES) for w in words)
    false = []
    for sentence, v, wpm, cond, x in corpus.others:
        r = recognizer.recognize(x)
        if r.command is not None:
            false.append(f"{sentence!r} {v} {wpm} {cond} -> {r.command} ({r.text!r}, {r.confidence:.2f})")
    assert false == []


@pytest.mark.slow
def test_real_people_stop_and_nothing_else(held_out_clips: list[vc.Clip], recognizer: voice.Recognizer) -> None:
    heard = [(c, recognizer.recognize(voice.read_wav(c.path)).command) for c in held_out_clips]
    stops = [got for c, got in heard if c.command == "stop"]
    assert stops and set(stops) <= {"stop", None}  # a stop clip is never another command
    assert stops.count("stop") >= 1  # a bare "stop" from a real person stops the robot
    false = [f"{c.path.name} -> {got}" for c, got in heard if c.command is None and got is not None]
    assert len(heard) - len(stops) >= 30
    assert false == []


class _FakeStream:
    """An input stream that plays ``samples`` in blocks, then ends (an empty block)."""

    def __init__(self, samples: np.ndarray) -> None:
        self.samples, self.pos, self.samplerate, self.closed = samples, 0, 16000, False

    def read(self, n: int):
        block = self.samples[self.pos : self.pos + n]
        self.pos += n
        return block.reshape(-1, 1), False

    def close(self) -> None:
        self.closed = True


@needs_espeak
def test_listener_thread_pushes_ids(tmp_path: Path, recognizer: voice.Recognizer) -> None:
    rng = np.random.default_rng(3)

    def hiss(n: int) -> np.ndarray:
        return (rng.standard_normal(n) * 20).astype(np.int16)

    def gap(s: float) -> np.ndarray:
        return hiss(int(s * 16000))

    def say(text: str) -> np.ndarray:
        x = synthesize(text, "en-us", 140, tmp_path / "say.wav")
        return x + hiss(len(x))

    audio = np.concatenate(
        [
            gap(0.6),
            say("robot stop"),
            gap(0.8),
            say("stop by the store"),
            gap(0.8),
            say("robot deactivate"),
            gap(0.8),
            say("confirm"),
            gap(0.8),
            say("audience mode"),
            gap(0.5),
        ]
    )
    q: queue.Queue[str] = queue.Queue()
    seen: list[voice.Recognition] = []
    stream = _FakeStream(audio)
    listener = voice.VoiceListener(
        q, recognizer=recognizer, on_recognition=seen.append, stream_factory=lambda rate, block, device: stream
    )
    listener.start()
    listener._thread.join(30)  # the fake stream ends, so the thread does too
    listener.stop()
    got = []
    while not q.empty():
        got.append(q.get_nowait())
    assert listener.error is None
    assert got == ["stop", "off", "show_mode"], [(r.command, r.text, r.reason) for r in seen]
    assert stream.closed


@needs_espeak
def test_cli_on_synthesized_files(corpus: SpeechCorpus, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    x = vc.synthesize("robot stop", "en-us", 140)
    cmd = write_wav(tmp_path / "cmd.wav", x)
    stereo = np.repeat(vc.add_noise(x, "pink20", 1)[:, None], 2, axis=1)  # noisy, as stereo 16 kHz
    st = write_wav(tmp_path / "st.wav", stereo, channels=2)
    other = write_wav(tmp_path / "other.wav", corpus.others[0][4])
    assert main(["voice", str(cmd), str(st), str(other), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)["results"]
    assert [r["command"] for r in res] == ["stop", "stop", None]
    assert all(set(r) == {"file", "command", "confidence"} for r in res)
    assert main(["voice", str(cmd)]) == 0
    assert capsys.readouterr().out.startswith(f"{cmd}: stop confidence")
