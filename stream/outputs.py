"""A run's outputs, as the command line asks for them (``run`` in ``stream.commands``, and ``stream.demo``).

`check_outputs` refuses bad output paths before anything runs; `open_sinks` opens the outputs ``--osc-out``,
``--llf-out``, ``--vmc-out`` and ``--serial`` ask for; `sink_errors`, `outputs_health` and `describe_sink_errors` say
what each sent, lost and changed to fit its format (for the report, the status line and the last line); `write_run`
writes a replay's recording and report (``stream.report``).
"""

from __future__ import annotations

import sys

import numpy as np

from offline.options import write_json


def check_outputs(args, model=None) -> None:
    """Refuse bad output paths before anything runs (a recording's format, for the model's kind when given, and
    folders)."""
    from stream.report import check_output_path, check_recording_path
    from stream.weight_frames import is_weight_model

    if getattr(args, "out", None):
        check_recording_path(args.out, None if model is None else ("weights" if is_weight_model(model) else "points"))
    if getattr(args, "report", None):
        check_output_path(args.report)


def weight_options(args) -> list[str]:
    """The options given that carry blendshape weights (they need a weight model)."""
    given = [
        ("--llf-in", args.llf_in),
        ("--vmc-in", args.vmc_in),
        ("--llf-out", args.llf_out),
        ("--vmc-out", args.vmc_out),
    ]
    return [name for name, value in given if value]


def open_sinks(args, model) -> list:
    from stream.net import parse_address
    from stream.osc.sink import OscSink
    from stream.serial.sink import SerialFrames

    sinks: list = []
    if args.osc_out:
        from stream.osc.floats import ENGINE_DATAGRAM, channel_names, encode_info
        from stream.weight_frames import is_weight_model

        kind = "weights" if is_weight_model(model) else "points"
        info = encode_info(
            kind,
            model.units,
            model.fps,
            args.lookahead,
            channel_names(kind, model.names, model.points),
            min(args.max_datagram, ENGINE_DATAGRAM),
        )
        sinks += [OscSink(parse_address(a), args.max_datagram, args.osc_layout, info, kind) for a in args.osc_out]
    if args.llf_out or args.vmc_out:
        from stream.livelink.link import LlfSink
        from stream.vmc.link import VmcSink
        from stream.weight_frames import require_weight_model

        channels = require_weight_model(model, weight_options(args)[0])
        sinks += [LlfSink(parse_address(a), channels, model.fps, args.llf_subject) for a in args.llf_out]
        sinks += [VmcSink(parse_address(a), channels) for a in args.vmc_out]
    if args.serial:
        from stream.serial.port import line_warning
        from stream.serial.sink import SerialSink

        if args.baud <= 0:
            raise ValueError(f"--baud must be positive, got {args.baud}")
        for url in args.serial:
            warning = line_warning(args.baud, model.components, model.fps, url=url)
            if warning:
                print(warning, file=sys.stderr)
            sinks.append(SerialFrames(SerialSink(url, model.amplitude, baud=args.baud), f"serial {url}"))
    return sinks


def passed_json(result) -> dict:
    """The report's ``passed_through`` (VMC clips the model has not, sent on unchanged), when there were any."""
    return {"passed_through": dict(result.passed)} if result.passed else {}


def _out_of_range(sink) -> dict[str, int]:
    """What a UDP output's format could not carry, by reason (``stream.limits``), the reasons that occurred."""
    return {k: v for k, v in getattr(sink, "out_of_range", {}).items() if v}


def _serial_counted(counts: dict[str, int]) -> dict[str, int]:
    """A serial output's drops by reason and what its packet could not carry, those that occurred."""
    from stream.serial.port import DROP_REASONS
    from stream.serial.sink import OUT_OF_RANGE

    return {k: v for k, v in counts.items() if v and (k in DROP_REASONS or k in OUT_OF_RANGE)}


def sink_errors(sinks) -> dict:
    """What each output lost or changed: OSC send errors and what a format could not carry, serial drops by reason."""
    out = {}
    for s in sinks:
        errors = getattr(s, "errors", 0)
        changed = _out_of_range(s)
        if errors or changed:
            out[f"{getattr(s, 'label', 'osc')} {s.address[0]}:{s.address[1]}"] = {
                **({"send_errors": errors} if errors else {}),
                **changed,
            }
        counts = getattr(s, "counts", None)
        if callable(counts):
            lost = _serial_counted(counts())
            if lost:
                out[getattr(s, "name", "serial")] = lost
    return out


def outputs_health(sinks) -> str:
    """The outputs' health for the status line: what each has sent, lost and changed."""
    parts = []
    for s in sinks:
        if hasattr(s, "errors") and hasattr(s, "sent"):
            changed = " ".join(f"{k} {v}" for k, v in _out_of_range(s).items())
            parts.append(
                f"{getattr(s, 'label', 'osc')} {s.address[0]}:{s.address[1]} sent {s.sent}"
                + (f" errors {s.errors}" if s.errors else "")
                + (f" {changed}" if changed else "")
            )
        counts = getattr(s, "counts", None)
        if callable(counts):
            c = counts()
            lost = " ".join(f"{k} {v}" for k, v in _serial_counted(c).items())
            parts.append(f"{getattr(s, 'name', 'serial')} sent {c.get('sent', 0)}" + (f" {lost}" if lost else ""))
    return ", ".join(parts)


def describe_sink_errors(sinks) -> str:
    errors = sink_errors(sinks)
    if not errors:
        return ""
    return "; outputs lost or changed: " + ", ".join(
        f"{name} " + " ".join(f"{k} {v}" for k, v in e.items()) for name, e in errors.items()
    )


def write_run(args, result, take, model) -> None:
    """A replay's recording (``--out``, any take format) and report (``--report``)."""
    from stream.report import plan_json, report_json, write_recording

    if args.out:
        write_recording(
            args.out,
            result.positions,
            take.fps,
            take.names,
            take.units,
            template=take,
            emitted_after_input=result.emitted_after_input,
            latency_s=result.latency_s,
            # A resumed replay's recording starts at its first frame out: each frame's output index.
            **({"index": result.first + np.arange(len(result.positions))} if result.first else {}),
        )
    if args.report:
        write_json(
            args.report,
            report_json(
                len(result.positions),
                take.points,
                take.fps,
                args.lookahead,
                [plan_json(f, p, model) for f, p in result.plans],
                model,
                result.latency_s[np.isfinite(result.latency_s)],
            ),
        )
