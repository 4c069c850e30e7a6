"""Voice-command benchmark: accuracy, false triggers and decode time on espeak-ng speech.

``python benchmarks/bench_voice.py [--voices en-us,en-gb,...] [--noise clean,pink20,white20] [--json]``

Synthesizes every command phrase in each voice at 120/140/160 words per minute and a set of non-command
sentences (near misses included), adds noise, and decodes all of it with :class:`kinemimic.voice.Recognizer`
in this process. Needs espeak-ng on PATH and pocketsphinx installed.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from kinemimic.voice.corpus import NON_COMMANDS

VOICES = "en-us,en-us+m3,en-us+f2,en-us+f4,en-gb"
SPEEDS = (120, 140, 160)
#: Reported apart: known to be confused by the en-us model on synthetic voices.
HARD_NEAR_MISSES = ("show off", "robot stopped", "turn it off")


def _noise(x: np.ndarray, kind: str, seed: int) -> np.ndarray:
    if kind == "clean":
        return x
    name, snr = kind.rstrip("0123456789"), float(kind[len(kind.rstrip("0123456789")) :] or 20)
    rng = np.random.default_rng(seed)
    n = rng.standard_normal(len(x))
    if name == "pink":
        spec = np.fft.rfft(n)
        k = np.arange(len(spec), dtype=np.float64)
        k[0] = 1.0
        n = np.fft.irfft(spec / np.sqrt(k), len(x))
    elif name != "white":
        raise SystemExit(f"--noise {kind}: use clean, pinkDB or whiteDB")
    n /= np.std(n)
    xf = x.astype(np.float64)
    power = float(np.mean(xf[np.abs(xf) > 0.02 * np.abs(xf).max()] ** 2))
    return np.clip(xf + n * np.sqrt(power / 10 ** (snr / 10)), -32768, 32767).astype(np.int16)


def main(argv: list[str] | None = None) -> int:
    """Print accuracy, false triggers and ms per utterance; 0 when espeak-ng and pocketsphinx are there."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--voices", default=VOICES, help=f"espeak-ng voices (default {VOICES})")
    ap.add_argument("--noise", default="clean,pink20,white20", help="conditions (default clean,pink20,white20)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args(argv)
    espeak = shutil.which("espeak-ng")
    if espeak is None:
        print("bench_voice: espeak-ng is not on PATH (apt-get install espeak-ng)", file=sys.stderr)
        return 2
    from kinemimic import voice

    voices, conds = args.voices.split(","), args.noise.split(",")
    rec = voice.Recognizer()
    stats: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    false, hard, misses, decode_s, n_utt = [], [], [], 0.0, 0
    with tempfile.TemporaryDirectory() as tmp:

        def say(text: str, v: str, wpm: int) -> np.ndarray:
            out = Path(tmp) / "u.wav"
            subprocess.run([espeak, "-v", v, "-s", str(wpm), "-w", str(out), text], check=True, capture_output=True)
            return voice.read_wav(out)

        def decode(x: np.ndarray) -> voice.Recognition:
            nonlocal decode_s, n_utt
            t0 = time.perf_counter()
            r = rec.recognize(x)
            decode_s += time.perf_counter() - t0
            n_utt += 1
            return r

        seed = 0
        for cid, phrases in voice.DEFAULT_PHRASES.items():
            for v in voices:
                for wpm in SPEEDS:
                    clean = say(phrases[0], v, wpm)
                    for c in conds:
                        seed += 1
                        r = decode(_noise(clean, c, seed))
                        ok = r.command == cid
                        for key in ("all", f"voice {v}", f"noise {c}", f"command {cid}"):
                            stats[key][0] += ok
                            stats[key][1] += 1
                        if not ok:
                            misses.append(f"{cid}/{v}/{wpm}/{c} -> {r.command} ({r.text!r} {r.reason})")
        n_non = 0
        for i, sentence in enumerate(NON_COMMANDS + HARD_NEAR_MISSES):
            for j, v in enumerate(voices):
                clean = say(sentence, v, SPEEDS[(i + j) % len(SPEEDS)])
                for c in conds:
                    seed += 1
                    r = decode(_noise(clean, c, seed))
                    if sentence in HARD_NEAR_MISSES:
                        hard.append(r.command is not None)
                        continue
                    n_non += 1
                    if r.command is not None:
                        false.append(f"{sentence!r}/{v}/{c} -> {r.command}")
    figures = {
        "accuracy": stats["all"][0] / stats["all"][1],
        "command_utterances": stats["all"][1],
        "false_triggers": len(false),
        "non_command_utterances": n_non,
        "hard_near_miss_triggers": f"{sum(hard)}/{len(hard)}",
        "ms_per_utterance": 1000.0 * decode_s / max(n_utt, 1),
        "breakdown": {k: v[0] / v[1] for k, v in sorted(stats.items()) if k != "all"},
    }
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    print(f"accuracy        {figures['accuracy']:.3f}  ({stats['all'][0]}/{stats['all'][1]} command utterances)")
    print(f"false triggers  {len(false)}  (of {n_non} non-command utterances)")
    print(f"hard near misses triggered {figures['hard_near_miss_triggers']}  ({', '.join(HARD_NEAR_MISSES)})")
    print(f"decode          {figures['ms_per_utterance']:.1f} ms per utterance")
    for k, v in figures["breakdown"].items():
        print(f"  {k:28s} {v:.3f}")
    for m in misses:
        print(f"  miss  {m}")
    for f in false:
        print(f"  FALSE {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
