"""``python -m stream``: calibrate a model, replay takes through the live processor.

- ``python -m stream``: the main job on the bundled sample (calibrate, replay in real time, write results).
- ``python -m stream calibrate TAKE -o MODEL.npz [learning options]``
- ``python -m stream run --model MODEL --replay TAKE --lookahead L [--realtime] [--out OUT.npz]``
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from offline.cli import (
    SAMPLE_REFS,
    add_choosing_arguments,
    add_settings_arguments,
    choosing_overrides,
    sample_path,
    settings_from,
    write_json,
)
from offline.errors import TakeError

# The refined method's latency-quality table (README): from 0.3 s on, more lookahead recovers no more of the
# whole-take targets on held-out takes, and less (0.2 s) loses a sixth of them.
DEFAULT_LOOKAHEAD_S = 0.3


def default_lookahead(fps: float, reach: int) -> int:
    """``ceil(0.3 s * fps)`` frames (18 at 60 fps), at least ``r_f + 2``."""
    return max(int(math.ceil(DEFAULT_LOOKAHEAD_S * fps - 1e-9)), reach + 2)
DEFAULT_OUT = Path("stream-out")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m stream",
        description="Live anticipation for facial capture: frames in, the same frames out a fixed number of "
                    "frames later, with anticipation before each expression. With no command, calibrates on "
                    f"the bundled sample, replays it in real time and writes the results into ./{DEFAULT_OUT}/.",
    )
    sub = p.add_subparsers(dest="command")
    cal = sub.add_parser("calibrate", help="learn a model from a calibration take (SPEC steps 1-8)")
    cal.add_argument("take", metavar="TAKE", help="calibration take (.npz, .csv, .c3d)")
    cal.add_argument("-o", "--output", required=True, metavar="MODEL.npz", help="where to save the model")
    cal.add_argument("--fps", type=float, default=None, help="frame rate; overrides the file's own")
    add_settings_arguments(cal)
    run = sub.add_parser("run", help="replay a recorded take through the processor")
    run.add_argument("--model", required=True, metavar="MODEL", help="a model from 'calibrate'")
    source = run.add_mutually_exclusive_group(required=True)
    source.add_argument("--replay", metavar="TAKE", help="the take to push through, frame by frame")
    source.add_argument("--osc-in", metavar="HOST:PORT",
                        help="listen for /face/frame bundles (host 127.0.0.1 unless given; port 0 picks one)")
    run.add_argument("--osc-out", action="append", default=[], metavar="HOST:PORT",
                     help="send /anticipation/frame bundles there (repeatable)")
    run.add_argument("--serial", action="append", default=[], metavar="URL",
                     help="send component packets to a serial port or any pyserial URL (loop://, a pty) "
                          "(repeatable)")
    run.add_argument("--max-datagram", type=int, default=8192, metavar="BYTES",
                     help="largest OSC datagram sent; larger frames go in chunks (default: %(default)s)")
    run.add_argument("--idle", type=float, default=None, metavar="SECONDS",
                     help="with --osc-in: stop after this long without traffic (default: wait for /face/end)")
    run.add_argument("--lookahead", type=int, default=None, metavar="L",
                     help="output frame k leaves when input k + L arrives; at least r_f + 2 (default: "
                          f"{DEFAULT_LOOKAHEAD_S:g} s at the model's frame rate, 18 frames at 60 fps)")
    run.add_argument("--realtime", action="store_true", help="push at the take's frame rate (default: as fast "
                                                            "as possible)")
    run.add_argument("--live", type=int, default=0, metavar="N",
                     help="add up to N confirmed expressions per component and sign to the bank as they "
                          "happen (default: %(default)s, off)")
    run.add_argument("--out", metavar="OUT.npz", help="record what left: positions and emitted_after_input")
    run.add_argument("--report", metavar="REPORT.json", help="write the plans and latency as JSON")
    run.add_argument("--fps", type=float, default=None, help="frame rate; overrides the file's own")
    run.add_argument("--quiet", action="store_true", help="no status line")
    add_choosing_arguments(run)
    send = sub.add_parser("send", help="stream a recorded take as /face/frame bundles")
    send.add_argument("take", metavar="TAKE")
    send.add_argument("--to", required=True, metavar="HOST:PORT", help="where to send (host 127.0.0.1 unless given)")
    send.add_argument("--fps", type=float, default=None, help="send at this rate (default: the take's)")
    send.add_argument("--max-datagram", type=int, default=8192, metavar="BYTES",
                      help="largest datagram; larger frames go in chunks (default: %(default)s)")
    send.add_argument("--no-end", action="store_true", help="do not send /face/end after the last frame")
    dump = sub.add_parser("serial-dump", help="print decoded serial packets", add_help=False)
    dump.add_argument("rest", nargs=argparse.REMAINDER)
    demo = sub.add_parser("demo", help="the main job (also what no command does)")
    demo.add_argument("--lookahead", type=int, default=None, metavar="L",
                      help=f"lookahead in frames (default: {DEFAULT_LOOKAHEAD_S:g} s, 18 frames at the sample's "
                           "60 fps)")
    demo.add_argument("--fast", action="store_true", help="replay as fast as possible instead of in real time")
    demo.add_argument("--out-dir", default=str(DEFAULT_OUT), help="folder for the results (default: %(default)s)")
    add_choosing_arguments(demo)
    return p


def plan_json(frame: int, plan, model=None) -> dict:
    if model is not None and model.settings.method == "refined":
        from offline.report import refined_target

        return {"decided_at_frame": frame, **refined_target(plan, model)}
    x = plan.trigger.expression
    return {
        "decided_at_frame": frame,
        "trigger": {"component": x.component, "start": x.start, "end": x.end if np.isfinite(x.end) else None,
                    "peak": x.peak},
        "window": [plan.window.start, plan.window.end],
        "winner": plan.choice.winner,
        "source_frame": plan.source.peak,
        "alpha": plan.window.alpha,
        "candidates": [{"component": q, "expression_peak": plan.choice.own[q].peak, "peak": c.peak, "cost": cost}
                       for q, (c, cost) in sorted(plan.choice.picked.items())],
        "scores": {str(q): v for q, v in sorted(plan.choice.scores.items())},
    }


def write_recording(path: str, replay, take) -> None:
    """``OUT.npz``: ``positions`` (T, N, 3), ``emitted_after_input`` (T,), plus fps and names (atomic)."""
    from offline.io import atomic_output

    with atomic_output(path) as tmp:
        extra = {"names": np.array(take.names)} if take.names else {}
        np.savez(tmp, positions=replay.positions, emitted_after_input=replay.emitted_after_input,
                 fps=take.fps, units=take.units, latency_s=replay.latency_s, **extra)


def report_json(replay, take, lookahead: int, model=None) -> dict:
    lat = replay.latency_s
    return {
        "frames": take.frames,
        "points": take.points,
        "fps": take.fps,
        "lookahead": lookahead,
        "latency_ms": 1000.0 * lookahead / take.fps,
        "measured_latency_ms": {"p50": float(1000 * np.percentile(lat, 50)),
                                "p99": float(1000 * np.percentile(lat, 99))},
        "method": model.settings.method if model is not None else None,
        "targets": [plan_json(f, p, model) for f, p in replay.plans],
    }


def cmd_calibrate(args) -> int:
    from offline.io import read_take
    from offline.pipeline import learn

    take = read_take(args.take, fps=args.fps)
    model = learn(take, settings_from(args))
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    model.save(args.output)
    print(f"{args.output}: {model.components} components, {model.bank.size} expressions in the bank, "
          f"filter reach {model.settings.filter.reach} frames (lookahead at least {model.settings.filter.reach + 2})")
    return 0


def open_sinks(args, model) -> list:
    from stream.live import OscSink, SerialFrames, parse_address

    sinks: list = [OscSink(parse_address(a), args.max_datagram) for a in args.osc_out]
    if args.serial:
        from stream.serial_link import SerialSink

        sinks += [SerialFrames(SerialSink(url, model.amplitude)) for url in args.serial]
    return sinks


def cmd_serve(args, model) -> int:
    from stream.live import Recorder, parse_address, serve

    recorder = Recorder() if args.out else None
    sinks = open_sinks(args, model) + ([recorder] if recorder else [])
    result = serve(model, args.lookahead, parse_address(args.osc_in), sinks, live=args.live, idle_s=args.idle,
                   log=sys.stderr)
    for s in sinks:
        s.close()
    if recorder is not None and recorder.positions:
        from offline.io import atomic_output

        with atomic_output(args.out) as tmp:
            np.savez(tmp, positions=np.array(recorder.positions), index=np.array(recorder.index),
                     emitted_after_input=np.array(recorder.released_by), components=np.array(recorder.components))
    dropped = ", ".join(f"{k} {v}" for k, v in sorted(result.dropped.items()) if v) or "none"
    print(f"{result.received} frames in, {result.emitted} out, {len(result.plans)} anticipations; "
          f"dropped: {dropped}", file=sys.stderr)
    return 0


def cmd_run(args) -> int:
    from offline.io import read_take
    from offline.model import Model
    from stream.replay import replay

    model = Model.load(args.model)
    chosen = choosing_overrides(args, model.settings)
    if chosen:
        model = replace(model, settings=replace(model.settings, **chosen))
    if model.settings.method == "refined":
        from offline.refined import Planner

        try:
            Planner.check_model(model)
        except ValueError as exc:
            raise TakeError(args.model, str(exc)) from None
    if args.lookahead is None:
        args.lookahead = default_lookahead(model.fps, model.settings.filter.reach)
    if args.osc_in:
        return cmd_serve(args, model)
    take = read_take(args.replay, fps=args.fps)
    sinks = open_sinks(args, model)
    result = replay(model, take, args.lookahead, realtime=args.realtime, live=args.live,
                    status=None if args.quiet else sys.stderr, sinks=sinks)
    for s in sinks:
        s.close()
    if args.out:
        write_recording(args.out, result, take)
    if args.report:
        write_json(args.report, report_json(result, take, args.lookahead, model))
    print(f"{take.frames} frames through, lookahead {args.lookahead} frames "
          f"({1000 * args.lookahead / take.fps:.0f} ms), {len(result.plans)} anticipations planned"
          + (f"; wrote {args.out}" if args.out else ""))
    return 0


def cmd_send(args) -> int:
    from offline.io import read_take
    from stream.live import parse_address, send_take

    take = read_take(args.take)
    fps = args.fps or take.fps
    to = parse_address(args.to)
    print(f"sending {take.frames} frames x {take.points} points to {to[0]}:{to[1]} at {fps:g} fps",
          file=sys.stderr)
    sent = send_take(take.positions, fps, to, realtime=True, max_datagram=args.max_datagram, end=not args.no_end)
    print(f"sent {sent} datagrams", file=sys.stderr)
    return 0


def cmd_demo(args) -> int:
    from offline.io import read_take, write_take
    from offline.pipeline import learn
    from stream.plots import plot_before_after
    from stream.replay import replay

    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    take = read_take(sample_path())
    print(f"calibrating on the bundled sample ({take.frames} frames x {take.points} markers at {take.fps:g} fps, "
          f"stabilised on {SAMPLE_REFS})")
    model = learn(take, replace(settings_from(parser_defaults(), SAMPLE_REFS), **choosing_overrides(args)))
    model.save(out / "model.npz")
    if args.lookahead is None:
        args.lookahead = default_lookahead(model.fps, model.settings.filter.reach)
    print(f"  {model.components} components, {model.bank.size} expressions in the bank")
    print(f"replaying it {'as fast as possible' if args.fast else 'in real time'} with a lookahead of "
          f"{args.lookahead} frames ({1000 * args.lookahead / take.fps:.0f} ms)")
    t0 = time.perf_counter()
    result = replay(model, take, args.lookahead, realtime=not args.fast, status=sys.stderr)
    print(f"  {len(result.plans)} anticipations planned in {time.perf_counter() - t0:.1f} s")
    write_take(out / "sample_anticipated.npz", result.positions, take.fps, take.names, take.units)
    write_recording(str(out / "recording.npz"), result, take)
    write_json(out / "report.json", report_json(result, take, args.lookahead, model))
    plot_before_after(model, take, result, out / "before_after.png")
    print(f"wrote {out}/: sample_anticipated.npz, recording.npz, report.json, model.npz, before_after.png")
    return 0


def parser_defaults() -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_settings_arguments(p)
    return p.parse_args([])


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.command is None:
        args = parser().parse_args(["demo"])
    try:
        if args.command == "calibrate":
            return cmd_calibrate(args)
        if args.command == "run":
            return cmd_run(args)
        if args.command == "send":
            return cmd_send(args)
        if args.command == "serial-dump":
            from stream.serial_link import main_dump

            return main_dump(args.rest)
        return cmd_demo(args)
    except (TakeError, ValueError) as exc:
        print(f"python -m stream: error: {exc}", file=sys.stderr)
        return 2
