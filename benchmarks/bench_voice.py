"""Voice-command benchmark: the confusion matrix, false triggers and decode time.

``python benchmarks/bench_voice.py [--set held-out|tuning|all] [--rates 110,150,180] [--noise clean,pink20,...]
[--json]``

Every spoken form of every command (``kinemimic.voice.DEFAULT_PHRASES``) is synthesized by each espeak-ng voice
of the set at each rate and with each noise condition (``kinemimic.voice.corpus``), and decoded by
:class:`kinemimic.voice.Recognizer` in this process. Non-command speech: the synthetic sentences (each in one
voice of the set, rate and noise by turns) and the real people's clips in the shared folder whose speakers
belong to the set (a clip of "stop" is the stop command). Needs espeak-ng and sox on PATH, pocketsphinx
installed, and the shared folder for the real clips.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter

from kinemimic import voice
from kinemimic.shared import shared_dir
from kinemimic.voice import corpus as vc

NONE = "none"


def confusion(pairs: list[tuple[str, str | None]], ids: list[str]) -> dict[str, dict[str, int]]:
    """``{said: {recognised or "none": count}}`` over all ``ids`` (rows and columns)."""
    counts = Counter((said, got or NONE) for said, got in pairs)
    return {a: {b: counts[(a, b)] for b in [*ids, NONE]} for a in ids}


def format_matrix(m: dict[str, dict[str, int]]) -> str:
    """The matrix as a fixed-width table, rows = said, columns = recognised as."""
    cols = list(next(iter(m.values())))
    w = max(len(c) for c in cols) + 1
    lines = ["said \\ heard".ljust(16) + "".join(c.rjust(w) for c in cols)]
    lines += [a.ljust(16) + "".join(str(m[a][c]).rjust(w) for c in cols) for a in m]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the figures; 0 when espeak-ng, sox and pocketsphinx are there."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", choices=("held-out", "tuning", "all"), default="held-out", help="voices and speakers")
    ap.add_argument("--rates", default="110,150,180", help=f"words per minute (default 110,150,180; corpus {vc.RATES})")
    ap.add_argument("--noise", default=",".join(vc.NOISES), help="conditions (clean, pink20, white20, brown10, ...)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args(argv)
    voices = {
        "held-out": vc.HELD_OUT_VOICES,
        "tuning": vc.TUNING_VOICES,
        "all": vc.TUNING_VOICES + vc.HELD_OUT_VOICES,
    }[args.set]
    rates = [int(r) for r in args.rates.split(",")]
    conds = args.noise.split(",")
    rec = voice.Recognizer()
    ids = list(voice.DEFAULT_PHRASES)
    pairs: list[tuple[str, str | None]] = []
    per_phrase: dict[str, list[int]] = {}
    wrong, false_syn, false_real, hard = [], [], [], []
    decode_s, n_utt, seed = 0.0, 0, 0

    def decode(x) -> voice.Recognition:
        nonlocal decode_s, n_utt
        t0 = time.perf_counter()
        r = rec.recognize(x)
        decode_s += time.perf_counter() - t0
        n_utt += 1
        return r

    for cid, phrases in voice.DEFAULT_PHRASES.items():
        for phrase in phrases:
            for v in voices:
                for wpm in rates:
                    clean = vc.synthesize(phrase, v, wpm)
                    for c in conds:
                        seed += 1
                        r = decode(vc.add_noise(clean, c, seed))
                        pairs.append((cid, r.command))
                        per_phrase.setdefault(phrase, [0, 0])
                        per_phrase[phrase][0] += r.command == cid
                        per_phrase[phrase][1] += 1
                        if r.command != cid:
                            wrong.append(f"{phrase!r} {v} {wpm} {c} -> {r.command} ({r.text!r} {r.reason})")
    for i, sentence in enumerate(vc.NON_COMMANDS + vc.HARD_NEAR_MISSES):
        v, wpm, c = voices[i % len(voices)], rates[i % len(rates)], conds[i % len(conds)]
        r = decode(vc.add_noise(vc.synthesize(sentence, v, wpm), c, 10_000 + i))
        if sentence in vc.HARD_NEAR_MISSES:
            hard.append(f"{sentence!r} -> {r.command}")
        elif r.command is not None:
            false_syn.append(f"{sentence!r} {v} {wpm} {c} -> {r.command} ({r.text!r})")
    shared = shared_dir()
    clips = [] if shared is None else vc.real_clips(shared)
    if args.set != "all":
        clips = [k for k in clips if vc.is_held_out_speaker(k.speaker) == (args.set == "held-out")]
    real_pairs: list[tuple[str, str | None]] = []
    for k in clips:
        r = decode(voice.read_wav(k.path))
        if k.command is not None:
            real_pairs.append((k.command, r.command))
        elif r.command is not None:
            false_real.append(f"{k.path.name} -> {r.command} ({r.text!r})")
    matrix = confusion(pairs, ids)
    commands = [c for c in ids if c != voice.CONFIRM]
    n_cmd = len(pairs)
    figures = {
        "set": args.set,
        "voices": list(voices),
        "rates": rates,
        "noise": conds,
        "confusion": matrix,
        "recognised": sum(a == b for a, b in pairs) / max(n_cmd, 1),
        "command_utterances": n_cmd,
        "wrong_command": sum(b is not None and a != b for a, b in pairs),
        "per_phrase": {p: v[0] / v[1] for p, v in per_phrase.items()},
        "synthetic_non_commands": len(vc.NON_COMMANDS),
        "synthetic_false_triggers": len(false_syn),
        "real_stop_clips": len(real_pairs),
        "real_stop_recognised": sum(b == "stop" for _a, b in real_pairs),
        "real_stop_wrong": sum(b not in (None, "stop") for _a, b in real_pairs),
        "real_non_command_clips": sum(k.command is None for k in clips),
        "real_false_triggers": len(false_real),
        "hard_near_misses": hard,
        "ms_per_utterance": 1000.0 * decode_s / max(n_utt, 1),
        "commands_acted_on": commands,
    }
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    print(f"voices ({args.set}): {', '.join(voices)}; rates {rates}; noise {conds}")
    print(format_matrix(matrix))
    print(
        f"recognised {figures['recognised']:.3f} of {n_cmd} command utterances; "
        f"as another command: {figures['wrong_command']}"
    )
    print(
        f"synthetic non-command sentences: {len(false_syn)} false triggers of {len(vc.NON_COMMANDS)}; "
        f"real non-command clips: {len(false_real)} of {figures['real_non_command_clips']}; "
        f"real stop clips: {figures['real_stop_recognised']}/{len(real_pairs)} stop, "
        f"{figures['real_stop_wrong']} another command"
    )
    print(f"decode {figures['ms_per_utterance']:.1f} ms per utterance")
    for p, v in figures["per_phrase"].items():
        print(f"  {p:18s} {v:.3f}")
    for line in wrong:
        print(f"  miss  {line}")
    for line in false_syn + false_real:
        print(f"  FALSE {line}")
    for line in hard:
        print(f"  near  {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
