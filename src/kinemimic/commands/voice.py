"""``kinemimic voice [FILE.wav ...] [--json]``: recognise spoken commands in WAV files, or listen live.

With files, each is one utterance (any rate, mono or stereo: mixed and resampled to 16 kHz mono); the raw
recognition is printed (``off`` is reported as heard, the confirmation gate is the live runtime's). Without
files, the microphone is read until Ctrl-C or ``--duration`` and each emitted command id is printed, with
``off`` held until "confirm".
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

from kinemimic.errors import ConfigError

DESCRIPTION = """\
Offline spoken commands (pocketsphinx, bundled en-us model). Phrases: stop (or robot stop), robot begin,
switch operator, robot deactivate (then "confirm" within a few seconds, live), audience mode (show mode), face
to face (mirror mode);
--list-phrases prints them (--json: {"commands": {id: [phrase, ...]}}); --phrases FILE (JSON: id -> phrase or
list) replaces them. With WAV files: one utterance per file, the result per file (--json: one object
{"results": [{"file", "command", "confidence"}]} on stdout). Without files: listen on the microphone.
"""


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``voice`` subcommand."""
    p = sub.add_parser(
        "voice",
        help="recognise spoken commands in WAV files or from the microphone",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("files", nargs="*", metavar="FILE.wav", help="WAV files, one utterance each")
    p.add_argument("--json", action="store_true", help="print one JSON object with the results")
    p.add_argument("--phrases", metavar="FILE", help="JSON file mapping command ids to phrases")
    p.add_argument("--list-phrases", action="store_true", help="print each command id with its spoken forms")
    p.add_argument(
        "--min-confidence",
        type=float,
        metavar="X",
        help="minimum confidence of a command, 0..1 (default 0.02; 'off' needs 0.12, 'start' 0.1, 'show_mode' "
        "0.25 and 'stop' 0.01 whatever X is)",
    )
    p.add_argument("--device", metavar="DEV", help="live: sounddevice input device (index or name)")
    p.add_argument("--duration", type=float, metavar="SEC", help="live: stop listening after SEC seconds")
    p.add_argument(
        "--confirm-window",
        type=float,
        default=5.0,
        metavar="SEC",
        help="live: seconds 'confirm' may follow 'robot deactivate' (default 5)",
    )
    p.set_defaults(func=run)


def _recognizer(args: argparse.Namespace):
    from kinemimic import voice

    phrases = voice.load_phrases(args.phrases) if args.phrases else None
    kwargs = {} if args.min_confidence is None else {"min_confidence": args.min_confidence}
    return voice.Recognizer(phrases, **kwargs)


def run(args: argparse.Namespace) -> int:
    """Run the command; 0 on success (bad input raises and the CLI exits 2)."""
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration}: must be > 0 s")
    if args.list_phrases:
        return _list_phrases(args)
    if args.files:
        return _run_files(args)
    if args.json:
        raise ConfigError("--json: needs WAV files (live listening prints one command per line)")
    return _run_live(args)


def _list_phrases(args: argparse.Namespace) -> int:
    from kinemimic import voice

    phrases = voice.load_phrases(args.phrases) if args.phrases else voice.normalize_phrases(None)
    if args.json:
        json.dump({"commands": {cid: list(ps) for cid, ps in phrases.items()}}, sys.stdout, separators=(",", ":"))
        sys.stdout.write("\n")
    else:
        for cid, ps in phrases.items():
            print(f"{cid}: {' | '.join(ps)}")
    return 0


def _run_files(args: argparse.Namespace) -> int:
    from kinemimic import voice

    rec = _recognizer(args)
    results = []
    for path in args.files:
        r = rec.recognize(voice.read_wav(path))
        results.append({"file": path, "command": r.command, "confidence": round(r.confidence, 4), "text": r.text})
        if not args.json:
            what = r.command if r.command is not None else f"- ({r.reason or 'nothing'})"
            heard = f' "{r.text}"' if r.text else ""
            print(f"{path}: {what} confidence {r.confidence:.2f}{heard}", flush=True)
    if args.json:
        out = [{k: v for k, v in res.items() if k != "text"} for res in results]
        json.dump({"results": out}, sys.stdout, separators=(",", ":"))
        sys.stdout.write("\n")
    return 0


def _run_live(args: argparse.Namespace) -> int:
    from kinemimic import voice

    device: int | str | None = args.device
    if isinstance(device, str) and device.isdigit():
        device = int(device)
    rec = _recognizer(args)
    gate = voice.CommandGate(window=args.confirm_window)
    lock = threading.Lock()

    def emit(cid: str) -> None:
        with lock:
            print(cid, flush=True)

    def heard(r: voice.Recognition) -> None:
        if r.command is None and r.text:
            print(f'(ignored "{r.text}": {r.reason})', file=sys.stderr, flush=True)
        elif gate.pending:
            print(f'("{r.text}": say "confirm" within {gate.window:g} s)', file=sys.stderr, flush=True)

    listener = voice.VoiceListener(emit, recognizer=rec, gate=gate, device=device, on_recognition=heard)
    listener.start()
    print("listening (Ctrl-C to stop)", file=sys.stderr, flush=True)
    end = None if args.duration is None else time.monotonic() + args.duration
    try:
        while listener.running and (end is None or time.monotonic() < end):
            time.sleep(0.05)
    finally:
        listener.stop()
    if listener.error is not None:
        from kinemimic.errors import LinkError

        raise LinkError(f"audio input stopped: {' '.join(str(listener.error).split())}")
    return 0
