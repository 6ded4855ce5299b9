"""``python -m stream``: calibrate a model, replay takes through the live processor.

- ``python -m stream``: the main job on the bundled sample (calibrate, replay in real time, write results).
- ``python -m stream calibrate TAKE -o MODEL.npz [learning options]``
- ``python -m stream run --model MODEL --replay TAKE --lookahead L [--realtime] [--out OUT.npz]``
- ``python -m stream run --model MODEL --osc-in | --llf-in | --vmc-in [HOST:]PORT [--osc-out ...] [--llf-out ...]
  [--vmc-out ...] [--serial ...]``: live inputs and outputs (``stream.live``, ``stream.llf_link``,
  ``stream.vmc_link``).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from offline.cli import (
    SAMPLE_REFS,
    add_choosing_arguments,
    add_performer_left,
    add_settings_arguments,
    choosing_overrides,
    load_model,
    sample_path,
    settings_from,
    write_json,
)
from offline.errors import TakeError, missing_extra
from stream.status import StatusLine, add_verbosity, live_status, setup_logging

# The refined method's latency-quality table (README): from 0.3 s on, more lookahead recovers no more of the
# whole-take targets on held-out takes, and less (0.2 s) loses a sixth of them.
DEFAULT_LOOKAHEAD_S = 0.3


def default_lookahead(fps: float, reach: int) -> int:
    """``ceil(0.3 s * fps)`` frames (18 at 60 fps), at least ``r_f + 2``."""
    return max(int(math.ceil(DEFAULT_LOOKAHEAD_S * fps - 1e-9)), reach + 2)
DEFAULT_OUT = Path("stream-out")
LLF_PORT = 11111  # where the Live Link Face app sends (stream.livelink_udp.PORT)
VMC_OUT = "127.0.0.1:39539"  # a VMC Marionette's port (stream.vmc.MARIONETTE_PORT)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m stream",
        description="Live anticipation for facial capture: frames in, the same frames out a fixed number of "
                    "frames later, with anticipation before each expression. With no command, calibrates on "
                    f"the bundled sample, replays it in real time and writes the results into ./{DEFAULT_OUT}/.",
    )
    sub = p.add_subparsers(dest="command")
    cal = sub.add_parser("calibrate", help="learn a model from a calibration take (SPEC steps 1-8)")
    add_verbosity(cal)
    cal.add_argument("take", metavar="TAKE", help="calibration take (.npz, .csv including Live Link Face, .c3d)")
    cal.add_argument("-o", "--output", required=True, metavar="MODEL.npz", help="where to save the model")
    cal.add_argument("--fps", type=float, default=None, help="frame rate; overrides the file's own")
    add_performer_left(cal)
    add_settings_arguments(cal)
    run = sub.add_parser("run", help="replay a recorded take, or serve OSC, through the processor")
    add_verbosity(run)
    run.add_argument("--model", required=True, metavar="MODEL", help="a model from 'calibrate'")
    source = run.add_mutually_exclusive_group(required=True)
    source.add_argument("--replay", metavar="TAKE", help="the take to push through, frame by frame")
    source.add_argument("--osc-in", metavar="HOST:PORT",
                        help="listen for /face/frame bundles (host 127.0.0.1 unless given; port 0 picks one)")
    source.add_argument("--llf-in", metavar="[HOST:]PORT", nargs="?", const=f"127.0.0.1:{LLF_PORT}",
                        help="listen for Live Link Face packets, weights (a weight model); alone: the app's port "
                             f"{LLF_PORT} on 127.0.0.1 (0.0.0.0:{LLF_PORT} hears a phone on the network)")
    source.add_argument("--vmc-in", metavar="[HOST:]PORT",
                        help="listen for VMC /VMC/Ext/Blend/Val frames up to each Blend/Apply (a weight model); "
                             "root and bone messages go out delayed with their frame")
    run.add_argument("--osc-out", action="append", default=[], metavar="HOST:PORT",
                     help="send /anticipation/frame bundles there (repeatable)")
    run.add_argument("--osc-layout", choices=("blob", "floats"), default="blob",
                     help="--osc-out's layout: blob (/anticipation/frame, float32 blob) or floats (/anticipation/"
                          "floats, one float32 argument per channel, for Unity's OscJack and Godot); both send "
                          "/anticipation/info (default: %(default)s)")
    run.add_argument("--llf-out", action="append", default=[], metavar="HOST:PORT",
                     help="send the weights as Live Link Face packets there, to Unreal's Live Link (repeatable)")
    run.add_argument("--llf-subject", metavar="NAME", default=None,
                     help="--llf-out's Live Link subject (default: the input's, else Anticipation)")
    run.add_argument("--vmc-out", action="append", default=[], metavar="HOST:PORT", nargs="?", const=VMC_OUT,
                     help=f"send the weights as VMC bundles there (alone: {VMC_OUT}, a Marionette) (repeatable)")
    run.add_argument("--serial", action="append", default=[], metavar="URL",
                     help="send component packets to a serial port or any pyserial URL (loop://, a pty) "
                          "(repeatable)")
    run.add_argument("--rescale", action="store_true",
                     help="with --replay: convert the model to the take's units when they differ (default: refuse)")
    run.add_argument("--resample", action="store_true",
                     help="with --replay: convert the model to the take's frame rate when it differs (default: "
                          "refuse)")
    run.add_argument("--baud", type=int, default=115200,
                     help="baud rate of every --serial port (default: %(default)s)")
    run.add_argument("--max-datagram", type=int, default=8192, metavar="BYTES",
                     help="largest OSC datagram sent; larger frames go in chunks (default: %(default)s)")
    run.add_argument("--idle", type=float, default=None, metavar="SECONDS",
                     help="with a live input: stop after this long without traffic (default: wait for "
                          "/face/end, or Ctrl-C)")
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
    add_performer_left(run)
    add_choosing_arguments(run)
    send = sub.add_parser("send", help="stream a recorded take as /face/frame bundles")
    add_verbosity(send)
    send.add_argument("take", metavar="TAKE")
    send.add_argument("--to", required=True, metavar="HOST:PORT", help="where to send (host 127.0.0.1 unless given)")
    send.add_argument("--fps", type=float, default=None, help="send at this rate (default: the take's)")
    send.add_argument("--max-datagram", type=int, default=8192, metavar="BYTES",
                      help="largest datagram; larger frames go in chunks (default: %(default)s)")
    send.add_argument("--no-end", action="store_true", help="do not send /face/end after the last frame")
    dump = sub.add_parser("serial-dump", help="print decoded serial packets", add_help=False)
    dump.add_argument("rest", nargs=argparse.REMAINDER)
    demo = sub.add_parser("demo", help="the main job (also what no command does)")
    add_verbosity(demo)
    demo.add_argument("--lookahead", type=int, default=None, metavar="L",
                      help=f"lookahead in frames (default: {DEFAULT_LOOKAHEAD_S:g} s, 18 frames at the sample's "
                           "60 fps)")
    demo.add_argument("--fast", action="store_true", help="replay as fast as possible instead of in real time")
    demo.add_argument("--weights", action="store_true",
                      help="run on the bundled blendshape take instead (35 s of a real Live Link Face CSV, ARKit's "
                           f"52 weights at 30 fps; lookahead {DEFAULT_LOOKAHEAD_S:g} s, 10 frames there)")
    demo.add_argument("--out-dir", default=None,
                      help=f"folder for the results (default: {DEFAULT_OUT}, with --weights {DEFAULT_OUT}-weights)")
    add_performer_left(demo)
    add_choosing_arguments(demo)
    return p


class Stop:
    """SIGINT and SIGTERM during a run: the first asks it to stop, flush the last frames and write what it has;
    a second one stops at once (a KeyboardInterrupt; outputs are atomic, so no partial file is left)."""

    def __init__(self):
        self.asked = False
        self.previous: dict = {}

    def __enter__(self) -> Stop:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.asked:
            raise KeyboardInterrupt
        self.asked = True
        print(f"\n{signal.Signals(signum).name}: stopping; the last frames are flushed and the outputs written "
              "(again to stop at once)", file=sys.stderr, flush=True)

    def __call__(self) -> bool:
        return self.asked

    def __exit__(self, *exc) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def check_outputs(args) -> None:
    """Refuse bad output paths before anything runs (a recording's format, folders)."""
    from stream.report import check_output_path, check_recording_path

    if getattr(args, "out", None):
        check_recording_path(args.out)
    if getattr(args, "report", None):
        check_output_path(args.report)


def cmd_calibrate(args) -> int:
    from offline.formats import read_take
    from offline.pipeline import learn

    take = read_take(args.take, fps=args.fps, performer_left=args.performer_left)
    model = learn(take, settings_from(args))
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    model.save(args.output)
    print(f"{args.output}: {model.components} components, {model.bank.size} expressions in the bank, "
          f"filter reach {model.settings.filter.reach} frames (lookahead at least {model.settings.filter.reach + 2})")
    return 0


def weight_options(args) -> list[str]:
    """The options given that carry blendshape weights (they need a weight model)."""
    given = [("--llf-in", args.llf_in), ("--vmc-in", args.vmc_in), ("--llf-out", args.llf_out),
             ("--vmc-out", args.vmc_out)]
    return [name for name, value in given if value]


def open_sinks(args, model) -> list:
    from stream.live import OscSink, SerialFrames, parse_address

    sinks: list = []
    if args.osc_out:
        from stream.osc_floats import ENGINE_DATAGRAM, channel_names, encode_info
        from stream.weight_frames import is_weight_model

        kind = "weights" if is_weight_model(model) else "points"
        info = encode_info(kind, model.units, model.fps, args.lookahead,
                           channel_names(kind, model.names, model.points), min(args.max_datagram, ENGINE_DATAGRAM))
        sinks += [OscSink(parse_address(a), args.max_datagram, args.osc_layout, info, kind) for a in args.osc_out]
    if args.llf_out or args.vmc_out:
        from stream.llf_link import LlfSink
        from stream.vmc_link import VmcSink
        from stream.weight_frames import require_weight_model

        channels = require_weight_model(model, weight_options(args)[0])
        sinks += [LlfSink(parse_address(a), channels, model.fps, args.llf_subject) for a in args.llf_out]
        sinks += [VmcSink(parse_address(a), channels) for a in args.vmc_out]
    if args.serial:
        from stream.serial_link import SerialSink, line_warning

        if args.baud <= 0:
            raise ValueError(f"--baud must be positive, got {args.baud}")
        for url in args.serial:
            warning = line_warning(args.baud, model.components, model.fps, url=url)
            if warning:
                print(warning, file=sys.stderr)
            sinks.append(SerialFrames(SerialSink(url, model.amplitude, baud=args.baud), f"serial {url}"))
    return sinks


def live_source(args, model):
    """The live input asked for: None for --osc-in (/face/frame), else a Live Link Face or VMC source."""
    if args.osc_in:
        return None
    from stream.weight_frames import require_weight_model

    limit = 1e3 * max(1.0, float(np.abs(model.x0).max())) if model.x0.size else 1e3
    if args.llf_in:
        from stream.llf_link import LlfSource

        return LlfSource(require_weight_model(model, "--llf-in"), limit)
    from stream.vmc_link import VmcSource

    return VmcSource(require_weight_model(model, "--vmc-in"), limit)


def cmd_serve(args, model) -> int:
    from stream.live import Recorder, parse_address, serve
    from stream.report import plan_json, report_json, write_recording

    listen = parse_address(args.osc_in or args.llf_in or args.vmc_in)
    source = live_source(args, model)
    recorder = Recorder() if args.out else None
    sinks = open_sinks(args, model) + ([recorder] if recorder else [])
    line = StatusLine(sys.stderr if args.verbosity >= 0 else None)

    def status(received, emitted, plans, dropped) -> None:
        if line.out is not None and time.monotonic() - line.last >= line.every:
            line.show(live_status(received, emitted, plans, dropped, outputs_health(sinks)))

    try:
        with Stop() as stop:
            result = serve(model, args.lookahead, listen, sinks, live=args.live, idle_s=args.idle,
                           should_stop=stop, keep_plans=bool(args.report),
                           summarise=lambda e: plan_json(e.frame, e.plan, model), on_status=status, source=source)
    finally:
        line.done()
        for s in sinks:
            s.close()
    written = []
    if recorder is not None and recorder.positions:
        write_recording(args.out, np.array(recorder.positions), model.fps, model.names, model.units,
                        index=np.array(recorder.index), emitted_after_input=np.array(recorder.released_by),
                        components=np.array(recorder.components))
        written.append(args.out)
    if args.report:
        write_json(args.report, report_json(result.received, model.points, model.fps, args.lookahead, result.plans,
                                            model, dropped=result.dropped, takes=result.takes,
                                            sink_errors=sink_errors(sinks), **passed_json(result)))
        written.append(args.report)
    dropped = ", ".join(f"{k} {v}" for k, v in sorted(result.dropped.items()) if v) or "none"
    print(f"{result.received} frames in, {result.emitted} out, {result.plan_count} anticipations"
          + (f", {result.takes} takes" if result.takes > 1 else "") + f"; dropped: {dropped}"
          + "".join(f"; passed through: {k.replace('_', ' ')} {v}" for k, v in result.passed.items())
          + describe_sink_errors(sinks) + (f"; wrote {', '.join(written)}" if written else ""), file=sys.stderr)
    return 0


def passed_json(result) -> dict:
    """The report's ``passed_through`` (VMC clips the model has not, sent on unchanged), when there were any."""
    return {"passed_through": dict(result.passed)} if result.passed else {}


def sink_errors(sinks) -> dict:
    """What each output lost: OSC send errors, serial drops by reason."""
    out = {}
    for s in sinks:
        errors = getattr(s, "errors", 0)
        if errors:
            out[f"{getattr(s, 'label', 'osc')} {s.address[0]}:{s.address[1]}"] = {"send_errors": errors}
        counts = getattr(s, "counts", None)
        if callable(counts):
            from stream.serial_link import DROP_REASONS

            lost = {k: v for k, v in counts().items() if v and k in DROP_REASONS}
            if lost:
                out[getattr(s, "name", "serial")] = lost
    return out


def outputs_health(sinks) -> str:
    """The outputs' health for the status line: what each has sent and lost."""
    parts = []
    for s in sinks:
        if hasattr(s, "errors") and hasattr(s, "sent"):
            parts.append(f"{getattr(s, 'label', 'osc')} {s.address[0]}:{s.address[1]} sent {s.sent}"
                         + (f" errors {s.errors}" if s.errors else ""))
        counts = getattr(s, "counts", None)
        if callable(counts):
            from stream.serial_link import DROP_REASONS

            c = counts()
            lost = " ".join(f"{k} {v}" for k, v in c.items() if v and k in DROP_REASONS)
            parts.append(f"{getattr(s, 'name', 'serial')} sent {c.get('sent', 0)}" + (f" {lost}" if lost else ""))
    return ", ".join(parts)


def describe_sink_errors(sinks) -> str:
    errors = sink_errors(sinks)
    if not errors:
        return ""
    return "; outputs lost: " + ", ".join(f"{name} " + " ".join(f"{k} {v}" for k, v in e.items())
                                          for name, e in errors.items())


def cmd_run(args) -> int:
    from offline.formats import read_take
    from stream.replay import replay

    check_outputs(args)
    model = load_model(args.model, args)
    if args.idle is not None and not args.idle > 0:
        raise ValueError(f"--idle must be a positive number of seconds, got {args.idle}")
    take = None
    if args.replay:
        from offline.pipeline import fit_to

        take = read_take(args.replay, fps=args.fps, performer_left=args.performer_left)
        # The model converted to the take (units, rate, point order) when asked; else a mismatch is one line.
        model = fit_to(take, model, rescale=args.rescale, resample=args.resample)
    elif args.rescale or args.resample:
        raise ValueError("--rescale and --resample apply to --replay (live input has no units or rate to read)")
    if weight_options(args):
        from stream.weight_frames import require_weight_model

        require_weight_model(model, weight_options(args)[0])
    if args.llf_subject is not None and not args.llf_out:
        raise ValueError("--llf-subject names the subject of --llf-out, which is not given")
    if args.osc_layout != "blob" and not args.osc_out:
        raise ValueError(f"--osc-layout {args.osc_layout} is the layout of --osc-out, which is not given")
    if args.lookahead is None:
        args.lookahead = default_lookahead(model.fps, model.settings.filter.reach)
    if args.lookahead < model.settings.filter.reach + 2:
        raise ValueError(f"the lookahead must be at least r_f + 2 = {model.settings.filter.reach + 2} frames, "
                         f"got {args.lookahead}")
    if args.osc_in or args.llf_in or args.vmc_in:
        return cmd_serve(args, model)
    sinks = open_sinks(args, model)
    try:
        with Stop() as stop:
            result = replay(model, take, args.lookahead, realtime=args.realtime, live=args.live,
                            status=None if args.verbosity < 0 else sys.stderr, sinks=sinks,
                            should_stop=stop)
    finally:
        for s in sinks:
            s.close()
    write_run(args, result, take, model)
    print(f"{len(result.positions)} frames through, lookahead {args.lookahead} frames "
          f"({1000 * args.lookahead / take.fps:.0f} ms), {len(result.plans)} anticipations planned"
          + describe_sink_errors(sinks) + (f"; wrote {args.out}" if args.out else ""))
    return 0


def write_run(args, result, take, model) -> None:
    """A replay's recording (``--out``, any take format) and report (``--report``)."""
    from stream.report import plan_json, report_json, write_recording

    if args.out:
        write_recording(args.out, result.positions, take.fps, take.names, take.units, template=take,
                        emitted_after_input=result.emitted_after_input, latency_s=result.latency_s)
    if args.report:
        write_json(args.report, report_json(len(result.positions), take.points, take.fps, args.lookahead,
                                            [plan_json(f, p, model) for f, p in result.plans], model,
                                            result.latency_s))


def cmd_send(args) -> int:
    from offline.formats import read_take
    from stream.live import parse_address, send_take

    take = read_take(args.take)
    fps = args.fps or take.fps
    to = parse_address(args.to)
    print(f"sending {take.frames} frames x {take.points} points to {to[0]}:{to[1]} at {fps:g} fps",
          file=sys.stderr)
    try:
        sent = send_take(take.positions, fps, to, realtime=True, max_datagram=args.max_datagram,
                         end=not args.no_end)
    except KeyboardInterrupt:
        print("interrupted" + ("; sent /face/end" if not args.no_end else ""), file=sys.stderr)
        return 130
    print(f"sent {sent} datagrams", file=sys.stderr)
    return 0


def cmd_demo(args) -> int:
    from offline.formats import read_take, write_take
    from offline.pipeline import learn
    try:
        from stream.plots import plot_before_after
    except ModuleNotFoundError:
        plot_before_after = None
    from stream.replay import replay

    weights = args.weights
    refs = None if weights else SAMPLE_REFS  # weights are never stabilised (SPEC B1)
    settings = replace(settings_from(parser_defaults(), refs), **choosing_overrides(args))
    if args.lookahead is not None and args.lookahead < settings.filter.reach + 2:
        raise ValueError(f"the lookahead must be at least r_f + 2 = {settings.filter.reach + 2} frames, "
                         f"got {args.lookahead}")
    out = Path(args.out_dir or (f"{DEFAULT_OUT}-weights" if weights else DEFAULT_OUT))
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    if weights:
        from stream import weight_demo

        take = read_take(weight_demo.weight_sample_path(), performer_left=args.performer_left)
        print(f"calibrating on the bundled blendshape take ({take.frames} frames x {take.points} ARKit channels at "
              f"{take.fps:g} fps, a Live Link Face CSV)")
    else:
        take = read_take(sample_path(), performer_left=args.performer_left)
        print(f"calibrating on the bundled sample ({take.frames} frames x {take.points} markers at {take.fps:g} "
              f"fps, stabilised on {SAMPLE_REFS})")
    model = learn(take, settings)
    model.save(out / "model.npz")
    if args.lookahead is None:
        args.lookahead = default_lookahead(model.fps, model.settings.filter.reach)
    print(f"  {model.components} components, {model.bank.size} expressions in the bank")
    print(f"replaying it {'as fast as possible' if args.fast else 'in real time'} with a lookahead of "
          f"{args.lookahead} frames ({1000 * args.lookahead / take.fps:.0f} ms)")
    t0 = time.perf_counter()
    result = replay(model, take, args.lookahead, realtime=not args.fast, status=sys.stderr)
    print(f"  {len(result.plans)} anticipations planned in {time.perf_counter() - t0:.1f} s")
    if weights:
        weight_demo.write_weight_recording(out, result, take)
        write_run(argparse.Namespace(out=None, report=str(out / "report.json"), lookahead=args.lookahead),
                  result, take, model)
        if weight_demo.plot(model, take, result, out / "before_after.png") is None:
            print("  (before_after.png skipped: matplotlib is not installed; pip install "
                  "'facial-anticipation[plots]')")
        print(f"wrote {out}/: {', '.join(weight_demo.OUTPUTS)}")
        return 0
    write_take(out / "sample_anticipated.npz", result.positions, take.fps, take.names, take.units)
    demo = argparse.Namespace(out=str(out / "recording.npz"), report=str(out / "report.json"),
                              lookahead=args.lookahead)
    write_run(demo, result, take, model)
    if plot_before_after is not None:
        plot_before_after(model, take, result, out / "before_after.png")
    else:
        print("  (before_after.png skipped: matplotlib is not installed; pip install 'facial-anticipation[plots]')")
    print(f"wrote {out}/: sample_anticipated.npz, recording.npz, report.json, model.npz, before_after.png")
    return 0


def parser_defaults() -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_settings_arguments(p)
    return p.parse_args([])


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "serial-dump":  # its own parser takes its options in any order, --help included
        from stream.serial_link import main_dump

        return main_dump(argv[1:])
    args = parser().parse_args(argv)
    if args.command is None:
        args = parser().parse_args(["demo"])
    setup_logging(args.verbosity)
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
    except OSError as exc:
        where = exc.filename or "output"
        print(f"python -m stream: error: {where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("python -m stream: interrupted", file=sys.stderr)
        return 130
    except ModuleNotFoundError as exc:
        line = missing_extra(exc)
        if line is None:
            raise
        print(f"python -m stream: error: {line}", file=sys.stderr)
        return 2
