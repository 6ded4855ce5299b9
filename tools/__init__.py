"""The checkout's tools: benchmarks, measurements and the bundled samples' cutters, each a thin ``main()``.

Run each from the repository root as a module, ``python -m tools.NAME [--help]`` (by path, ``python tools/NAME.py``,
a tool finds ``tools.common`` only with the root on ``PYTHONPATH``); tests import them as ``from tools import
quality``. The package is not installed with ``offline`` and ``stream``: it lives in the checkout only.

- ``bench_offline``: seconds and peak memory of ``offline.anticipate`` on synthetic takes, beside a numpy floor.
- ``bench_stream``: per-frame cost of ``stream.Processor.push`` and its memory over a long stream.
- ``bench_io``: wall latency per frame of the live OSC and VMC paths over 127.0.0.1, beside a python-osc echo.
- ``bench_batch``: ``python -m offline batch`` on a local Dask cluster against the same takes in one process.
- ``latency_quality``: what the live stream loses against offline, at each lookahead (SPEC 18).
- ``quality``: does the anticipation read as anticipation; both methods on the real takes, from the arrays.
- ``soak``: an hour of a real take through ``python -m stream run`` on loopback: memory, latency, frames lost.
- ``fuzz_osc``: the live OSC input under hostile traffic, the processor as a black box in its own process.
- ``fuzz_flood``: ``--flood RATE`` hostile datagrams a second of every kind beside a 60 fps sender, against a clean run.
- ``make_sample``: cut the bundled sample take out of the shared AnimFace recording.
- ``make_weight_sample``: cut the bundled blendshape sample out of the shared Live Link Face recording.
- ``make_goldens``: write the conformance goldens under ``tests/data/`` (both methods, offline and the stream).
- ``figures``: run the commands behind the figures in README.md and docs/, and write them into ``docs/figures.json``.
- ``module_map``: write ``docs/architecture.md``, one line a module, from the modules' docstrings.
- ``common``: what the tools share: the options their command lines repeat, their JSON, a child's environment.
"""
