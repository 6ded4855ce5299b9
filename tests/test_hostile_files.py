"""Tampered models and hostile takes: one line naming the file and the problem, exit status 2, nothing allocated
beyond what the file's headers allow and nothing written.

Archives are built here byte by byte where numpy would not write them (a member whose ``.npy`` header lies, a
decompression bomb), with `write_zip`: a zip64 archive of raw-deflated members.
"""

from __future__ import annotations

import io
import json
import math
import re
import struct
import subprocess
import sys
import tracemalloc
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from offline.cli import main as offline_main
from offline.errors import TakeError
from offline.formats import read_take
from offline.model import Model
from offline.options import sample_path
from offline.pipeline import learn
from offline.take import Take
from stream.cli import main as stream_main

REFS = ("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop")
BOMB_BYTES = 4_660_000_000  # what the bomb decompresses to
MEMORY_LIMIT = 64 << 20  # what reading a hostile file may allocate at most (tracemalloc's peak)


# ------------------------------------------------------------------------------------------ building archives


def npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asanyarray(a), allow_pickle=False)
    return buf.getvalue()


def npy_header(shape: tuple[int, ...], dtype: str) -> bytes:
    buf = io.BytesIO()
    header = {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)), "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(buf, header)
    return buf.getvalue()


Member = tuple[bytes, int, int]  # raw-deflated data, CRC-32 and size of what it inflates to


def deflated(data: bytes) -> Member:
    c = zlib.compressobj(6, zlib.DEFLATED, -15)
    return c.compress(data) + c.flush(), zlib.crc32(data), len(data)


def zero_bomb(head: bytes, zeros: int) -> Member:
    """`head`, then `zeros` zero bytes, deflated: one fully flushed block of zeros repeated (about 1000:1)."""
    block = 1 << 24
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    parts = [c.compress(head) + c.flush(zlib.Z_FULL_FLUSH)]
    same = c.compress(bytes(block)) + c.flush(zlib.Z_FULL_FLUSH)  # after a full flush, the same bytes each time
    count, rest = divmod(zeros, block)
    parts += [same] * count + [c.compress(bytes(rest)) + c.flush()]
    crc = zlib.crc32(head)
    zero = bytes(block)
    for _ in range(count):
        crc = zlib.crc32(zero, crc)
    return b"".join(parts), zlib.crc32(bytes(rest), crc), len(head) + zeros


def write_zip(path: Path, members: dict[str, Member]) -> Path:
    """A zip64 archive of raw-deflated members (sizes in zip64 extra fields, as zipfile reads them)."""
    out, central = bytearray(), bytearray()
    for name, (data, crc, size) in members.items():
        fname, offset = name.encode(), len(out)
        extra = struct.pack("<HHQQ", 1, 16, size, len(data))
        out += (
            struct.pack(
                "<IHHHHHIIIHH", 0x04034B50, 45, 0, 8, 0, 0x21, crc, 0xFFFFFFFF, 0xFFFFFFFF, len(fname), len(extra)
            )
            + fname
            + extra
            + data
        )
        cextra = struct.pack("<HHQQQ", 1, 24, size, len(data), offset)
        central += (
            struct.pack(
                "<IHHHHHHIIIHHHHHII",
                0x02014B50,
                45,
                45,
                0,
                8,
                0,
                0x21,
                crc,
                0xFFFFFFFF,
                0xFFFFFFFF,
                len(fname),
                len(cextra),
                0,
                0,
                0,
                0,
                0xFFFFFFFF,
            )
            + fname
            + cextra
        )
    start, n = len(out), len(members)
    out += central
    end64 = len(out)
    out += struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, 45, 45, 0, 0, n, n, len(central), start)
    out += struct.pack("<IIQI", 0x07064B50, 0, end64, 1)
    out += struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, n, n, 0xFFFFFFFF, 0xFFFFFFFF, 0)
    path.write_bytes(bytes(out))
    return path


def as_members(arrays: dict[str, np.ndarray]) -> dict[str, Member]:
    return {f"{k}.npy": deflated(npy(v)) for k, v in arrays.items()}


# ------------------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory) -> tuple[Path, Path, dict[str, np.ndarray], dict]:
    """A model learned on the bundled sample, its arrays and metadata, and the take it applies to."""
    tmp = tmp_path_factory.mktemp("hostile")
    take = read_take(sample_path())
    model_path = tmp / "good.npz"
    learn(take, stabilize=REFS).save(model_path)
    with np.load(model_path) as data:
        arrays = {k: data[k] for k in data.files}
    return model_path, sample_path(), arrays, json.loads(str(arrays["meta"]))


def tampered(path: Path, arrays: dict, meta: dict, **changes) -> Path:
    out = dict(arrays)
    out["meta"] = np.array(json.dumps(meta))
    out.update(changes)
    np.savez(path, **out)
    return path


def with_meta(meta: dict, **changes) -> dict:
    out = json.loads(json.dumps(meta))
    for key, value in changes.items():
        where = out
        *parents, last = key.split("__")
        for p in parents:
            where = where[p]
        where[last] = value
    return out


def nested(depth: int) -> list:
    """A list `depth` lists deep, ``[[...[]...]]``."""
    out: list = []
    for _ in range(depth - 1):
        out = [out]
    return out


def one_line_error(err: str, path: Path, problem: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert f"{path}: " in lines[0] and problem in lines[0], lines[0]


def refused_everywhere(model: Path, take: Path, problem: str, capsys, tmp_path: Path) -> None:
    """Model.load and both CLIs refuse the model with one line naming it and `problem`; exit 2; nothing written."""
    with pytest.raises(TakeError) as err:
        Model.load(model)
    assert str(err.value).startswith(f"{model}: ") and problem in str(err.value) and "\n" not in str(err.value)
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    assert offline_main([str(take), "--model", str(model), "-o", str(out / "a.npz"), "--quiet"]) == 2
    one_line_error(capsys.readouterr().err, model, problem)
    assert (
        stream_main(["run", "--model", str(model), "--replay", str(take), "--out", str(out / "b.npz"), "--quiet"]) == 2
    )
    one_line_error(capsys.readouterr().err, model, problem)
    assert list(out.iterdir()) == []


# ------------------------------------------------------------------------------------------ tampered models

MODEL_CASES: dict[str, tuple[Callable[[dict, dict], dict], str]] = {
    # name: (the arrays to save, given the good arrays and metadata; what the message says)
    "metadata is a list": (lambda a, m: {**a, "meta": np.array(json.dumps([1, 2]))}, "metadata is a JSON list"),
    "metadata is a number": (lambda a, m: {**a, "meta": np.array("3")}, "metadata is a JSON int"),
    "a member nested 100000 deep": (  # json.loads raised RecursionError on it
        lambda a, m: {**a, "meta": np.array(json.dumps(m)[:-1] + ', "deep": ' + "[" * 100_000 + "]" * 100_000 + "}")},
        "its metadata is JSON nested 100001 levels deep, at most 32 are read",
    ),
    "settings nested 33 deep": (
        lambda a, m: {**a, "meta": np.array(json.dumps(with_meta(m, settings__deep=nested(31))))},
        "its metadata is JSON nested 33 levels deep, at most 32 are read",
    ),
    "fps is text": (lambda a, m: {**a, "meta": np.array(json.dumps(with_meta(m, fps="sixty")))}, "'fps' is 'sixty'"),
    "fps 1e7": (lambda a, m: {**a, "meta": np.array(json.dumps(with_meta(m, fps=1e7)))}, "fps must lie in (0, 10000]"),
    "fps NaN": (lambda a, m: {**a, "meta": np.array(json.dumps(with_meta(m, fps=math.nan)))}, "fps must lie in"),
    "fps 0": (lambda a, m: {**a, "meta": np.array(json.dumps(with_meta(m, fps=0)))}, "fps must lie in"),
    "names not a list": (lambda a, m: {**a, "meta": np.array(json.dumps(with_meta(m, names=5)))}, "'names' is 5"),
    "frames text": (lambda a, m: {**a, "meta": np.array(json.dumps(with_meta(m, frames="x")))}, "'frames' is 'x'"),
    "theta text": (
        lambda a, m: {**a, "meta": np.array(json.dumps(with_meta(m, settings__theta="abc")))},
        "theta must be a number, got 'abc'",
    ),
    "thresholds a list": (
        lambda a, m: {**a, "meta": np.array(json.dumps(with_meta(m, settings__thresholds=[1])))},
        "thresholds must be a JSON object",
    ),
    "gains text": (
        lambda a, m: {**a, "meta": np.array(json.dumps(with_meta(m, settings__filter__gains="01")))},
        "filter gains must be a list of numbers",
    ),
    "max_expression 1e7": (
        lambda a, m: {**a, "meta": np.array(json.dumps(with_meta(m, settings__thresholds__max_expression_s=1e7)))},
        "max_expression must be at most 600 s",
    ),
    "buffers too large": (  # every setting in range, but 600 s at 5000 fps of 41 points is gigabytes of rings
        lambda a, m: {
            **a,
            "meta": np.array(json.dumps(with_meta(m, fps=5000.0, settings__thresholds__max_expression_s=600.0))),
        },
        "imply live buffers of",
    ),
    "label outside": (
        lambda a, m: {**a, "label": np.where(np.arange(41) == 5, 99, a["label"])},
        "label holds 99 at [5]; the model has components 0..14",
    ),
    "reference outside": (lambda a, m: {**a, "reference_index": a["reference_index"] + 400}, "reference_index holds"),
    "bank component outside": (lambda a, m: {**a, "bank_component": a["bank_component"] + 99}, "bank_component holds"),
    "bank sign 0": (lambda a, m: {**a, "bank_sign": a["bank_sign"] * 0}, "bank_sign holds 0"),
    "amplitude NaN": (lambda a, m: {**a, "amplitude": a["amplitude"] * np.nan}, "amplitude must hold finite values"),
    "amplitude negative": (lambda a, m: {**a, "amplitude": -a["amplitude"]}, "amplitude must hold finite values"),
    "x0 short": (lambda a, m: {**a, "x0": a["x0"][:-1]}, "axis has shape (41, 3), expected (40, 3)"),
    "label short": (lambda a, m: {**a, "label": a["label"][:-1]}, "label has shape (40,), expected (41,)"),
    "bank faces short": (
        lambda a, m: {**a, "bank_displacement": a["bank_displacement"][:3]},
        "bank_displacement has shape (3, 41, 3), expected (110, 41, 3)",
    ),
    "label of floats": (lambda a, m: {**a, "label": a["label"].astype(float)}, "label has dtype float64"),
    "label of objects": (lambda a, m: {**a, "label": a["label"].astype(object)}, "label has dtype object"),
    "no axis": (lambda a, m: {k: v for k, v in a.items() if k != "axis"}, "no 'axis' array"),
}


@pytest.mark.parametrize("case", list(MODEL_CASES))
def test_a_tampered_model_is_one_line_everywhere(calibrated, case, capsys, tmp_path):
    _, take, arrays, meta = calibrated
    make, problem = MODEL_CASES[case]
    path = tmp_path / "model.npz"
    np.savez(path, **make(arrays, meta))
    refused_everywhere(path, take, problem, capsys, tmp_path)


def test_a_truncated_model_a_text_file_and_a_single_array_are_not_models(calibrated, capsys, tmp_path):
    good, take, _, _ = calibrated
    cut = tmp_path / "cut.npz"
    data = good.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    refused_everywhere(cut, take, "not a model file (a damaged or truncated zip file", capsys, tmp_path)
    text = tmp_path / "text.npz"
    text.write_text("hello\n")
    refused_everywhere(text, take, "not a model file (not a zip file)", capsys, tmp_path)
    single = tmp_path / "single.npz"
    with open(single, "wb") as fh:
        np.save(fh, np.zeros(3))
    refused_everywhere(single, take, "a single .npy array", capsys, tmp_path)


def low_memory(load: Callable[[], object]) -> None:
    """`load()` raises a TakeError and allocates at most `MEMORY_LIMIT` bytes on the way (tracemalloc's peak)."""
    tracemalloc.start()
    try:
        with pytest.raises(TakeError):
            load()
        assert tracemalloc.get_traced_memory()[1] < MEMORY_LIMIT
    finally:
        tracemalloc.stop()


@pytest.mark.slow
def test_a_model_bomb_is_refused_before_it_is_inflated(calibrated, capsys, tmp_path):
    """A few MB on disk that inflate to 4.66 GB: a bank of 4.7 million faces (its headers agree with each other),
    refused from the headers and the metadata (15 components over 720 frames hold 10,800 expressions at most)."""
    _, take, arrays, meta = calibrated
    entries = BOMB_BYTES // (41 * 3 * 8)
    members = as_members({k: v for k, v in arrays.items() if not k.startswith("bank_")})
    for key in ("component", "sign", "start", "end", "peak", "value", "duration", "rise_peak"):
        members[f"bank_{key}.npy"] = zero_bomb(
            npy_header((entries,), "<i8" if key in ("component", "sign") else "<f8"), entries * 8
        )
    members["bank_displacement.npy"] = zero_bomb(npy_header((entries, 41, 3), "<f8"), entries * 41 * 3 * 8)
    bomb = write_zip(tmp_path / "bomb.npz", members)
    assert bomb.stat().st_size < 8_000_000
    problem = f"a bank of {entries} expressions from 15 components over 720 frames"
    low_memory(lambda: Model.load(bomb))
    refused_everywhere(bomb, take, problem, capsys, tmp_path)


@pytest.mark.slow
def test_a_model_member_larger_than_its_header_or_unknown_is_never_inflated(calibrated, capsys, tmp_path):
    """Bank faces whose header says (110, 41, 3) but whose member inflates to 4.66 GB are refused from the zip
    directory; an unknown member of 4.66 GB is not read at all; x0's header claiming 24 TB is refused."""
    good, take, arrays, meta = calibrated
    members = as_members(arrays)
    members["bank_displacement.npy"] = zero_bomb(npy_header((110, 41, 3), "<f8"), BOMB_BYTES)
    lying = write_zip(tmp_path / "lying.npz", members)
    low_memory(lambda: Model.load(lying))
    refused_everywhere(
        lying,
        take,
        "key 'bank_displacement': its header describes float64 (110, 41, 3) (108 KB), but the member holds 4.66 GB",
        capsys,
        tmp_path,
    )
    members = as_members(arrays)
    members["junk.npy"] = zero_bomb(npy_header((BOMB_BYTES,), "|u1"), BOMB_BYTES)
    junk = write_zip(tmp_path / "junk.npz", members)
    tracemalloc.start()
    try:
        model = Model.load(junk)
        assert tracemalloc.get_traced_memory()[1] < MEMORY_LIMIT
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(model.bank.displacement, Model.load(good).bank.displacement)
    members = as_members(arrays)
    members["x0.npy"] = deflated(npy_header((10**12, 3), "<f8") + bytes(64))
    huge = write_zip(tmp_path / "huge.npz", members)
    refused_everywhere(huge, take, "axis has shape (41, 3), expected (1000000000000, 3)", capsys, tmp_path)


def test_a_model_built_by_learning_passes_its_checks(calibrated):
    good, _, _, _ = calibrated
    model = Model.load(good)
    model.check()
    assert model.live_bytes() < 1 << 24


# ------------------------------------------------------------------------------------------- hostile takes


def take_npz(tmp_path: Path, name: str, members: dict[str, Member]) -> Path:
    return write_zip(tmp_path / name, members)


def test_a_take_whose_header_claims_24_tb_is_refused_before_allocating(tmp_path, capsys):
    members = {
        "positions.npy": deflated(npy_header((10**9, 10**3, 3), "<f8") + bytes(96)),
        "fps.npy": deflated(npy(np.float64(60.0))),
    }
    path = take_npz(tmp_path, "claims.npz", members)
    with pytest.raises(TakeError) as err:
        read_take(path)
    message = str(err.value)
    assert (
        message.startswith(f"{path}: ")
        and "'positions' (float64 (1000000000, 1000, 3), as float64) would take 24 TB; at most" in message
    )
    assert offline_main([str(path), "--quiet"]) == 2
    one_line_error(capsys.readouterr().err, path, "would take 24 TB")
    # The same header over the data it describes would pass the budget; the data it lacks is refused on reading.
    small = {
        "positions.npy": deflated(npy_header((100, 4, 3), "<f8") + bytes(96)),
        "fps.npy": deflated(npy(np.float64(60.0))),
    }
    with pytest.raises(
        TakeError,
        match=r"key 'positions': its header describes float64 \(100, 4, 3\) \(9.6 KB\), "
        r"but the member holds 96 B",
    ):
        read_take(take_npz(tmp_path, "short.npz", small))


@pytest.mark.slow
def test_a_take_bomb_is_refused_before_it_is_inflated(tmp_path, capsys):
    """A few MB that inflate to 4.66 GB of float32 positions (9.3 GB as float64, beyond the budget), refused from
    the header; positions whose header says (100, 41, 3) but whose member inflates to 4.66 GB, from the directory.
    Both carry a names key that does not fit: the cheap check comes too late for a reader that inflates first."""
    frames = BOMB_BYTES // (41 * 3 * 4)
    names = deflated(npy(np.array(["a", "b"])))
    fps = deflated(npy(np.float64(60.0)))
    members = {
        "positions.npy": zero_bomb(npy_header((frames, 41, 3), "<f4"), frames * 41 * 3 * 4),
        "fps.npy": fps,
        "names.npy": names,
    }
    path = take_npz(tmp_path, "bomb.npz", members)
    assert path.stat().st_size < 8_000_000
    low_memory(lambda: read_take(path))
    problem = f"'positions' (float32 ({frames}, 41, 3), as float64) would take 9.32 GB; at most"
    with pytest.raises(TakeError, match=re.escape(problem)):
        read_take(path)
    assert stream_main(["calibrate", str(path), "-o", str(tmp_path / "m.npz")]) == 2
    one_line_error(capsys.readouterr().err, path, problem)
    assert not (tmp_path / "m.npz").exists()
    members = {"positions.npy": zero_bomb(npy_header((100, 41, 3), "<f4"), BOMB_BYTES), "fps.npy": fps}
    lying = take_npz(tmp_path, "lying.npz", members)
    low_memory(lambda: read_take(lying))
    with pytest.raises(TakeError, match="but the member holds 4.66 GB"):
        read_take(lying)


@pytest.mark.parametrize(
    ("members", "problem"),
    [
        ({"names.npy": deflated(npy_header((2,), "<U10000000") + bytes(80_000_000))}, "holds strings of 40000000"),
        ({"faces.npy": deflated(npy(np.zeros((1000, 3), np.int64)))}, "more than 16 triangles per point"),
        ({"valid.npy": deflated(npy_header((10**12,), "|b1"))}, "'valid' must be a (5,) bool array"),
        ({"fps.npy": deflated(npy(np.float64(1e7)))}, "fps must be at most 10000, got 1e+07"),
        ({"fps.npy": deflated(npy_header((10**10,), "<f8"))}, "'fps' must be one positive number, got float64"),
    ],
    ids=["huge names", "too many faces", "huge valid", "fps 1e7", "huge fps"],
)
def test_a_take_key_out_of_proportion_is_refused_from_its_header(tmp_path, members, problem):
    base = {"positions.npy": deflated(npy(np.zeros((5, 2, 3)))), "fps.npy": deflated(npy(np.float64(60.0)))}
    path = take_npz(tmp_path, "take.npz", {**base, **members})
    with pytest.raises(TakeError) as err:
        read_take(path)
    assert str(err.value).startswith(f"{path}: ") and problem in str(err.value)


def test_a_text_file_named_npz_is_one_line(tmp_path):
    path = tmp_path / "take.npz"
    path.write_text("frame,time_s\n")
    with pytest.raises(TakeError, match=r"take\.npz: not a readable \.npz archive \(not a zip file\)$"):
        read_take(path)


# ------------------------------------------------------------------------------------------ CSV from elsewhere


@pytest.mark.parametrize(
    ("data", "problem"),
    [
        (b"frame;time_s;A_X;A_Y;A_Z\n0;0.0;1;2;3\n1;0.1;1;2;3\n", "looks semicolon-separated (line 1, "),
        (b"frame;time_s;A_X;A_Y;A_Z\n0;0,0;1,5;2;3\n1;0,1;1;2;3\n", "looks semicolon-separated"),
        (b"frame\ttime_s\tA_X\tA_Y\tA_Z\n0\t0.0\t1\t2\t3\n", "looks tab-separated"),
        (b"X_0;Y_0;Z_0\n1;2;3\n", "looks semicolon-separated"),
        (b"frame,time_s,A_X,A_Y,A_Z\n,,,,\n , , ,,\n", "the take has no frames (the file has only a header)"),
        (b"frame,time_s,A_X,A_Y,A_Z\n0,0.0,1,2,3\n1,0.1,1,2,\xe9\n", "not a UTF-8 text file (byte 0xe9 on line 3)"),
        ("frame,time_s,A_X,A_Y,A_Z\n0,0,1,2,3\n".encode("utf-16"), "not a UTF-8 text file (it begins like UTF-16"),
    ],
    ids=[
        "semicolons",
        "semicolons and decimal commas",
        "tabs",
        "openface semicolons",
        "padding rows",
        "latin-1",
        "utf-16",
    ],
)
def test_a_csv_from_a_spreadsheet_is_one_line(tmp_path, data, problem, capsys):
    path = tmp_path / "take.csv"
    path.write_bytes(data)
    with pytest.raises(TakeError) as err:
        read_take(path, fps=60.0)
    assert str(err.value).startswith(f"{path}: ") and problem in str(err.value) and "\n" not in str(err.value)
    assert offline_main([str(path), "--quiet", "--fps", "60"]) == 2
    one_line_error(capsys.readouterr().err, path, problem)


# ------------------------------------------------------------------------------------------ numerical failures


@pytest.mark.parametrize(
    ("point", "stabilize"),
    [(20, ()), (20, REFS), (0, REFS), (10, REFS)],
    ids=["plain", "stabilised", "a reference", "the last reference"],
)
def test_a_huge_sample_fails_learning_by_the_file_and_point(tmp_path, point, stabilize, capsys):
    take = read_take(sample_path())
    x = take.positions.copy()
    x[100, point, 0] = 1e300
    path = tmp_path / "huge.npz"
    np.savez(path, positions=x, fps=60.0, names=np.array(take.names), units="cm")
    name = take.names[point]
    with pytest.raises(TakeError) as err:
        learn(Take(x, 60.0, take.names, "cm", source=str(path)), stabilize=stabilize)
    message = str(err.value)
    assert message.startswith(f"{path}: point {name!r} has samples too large to analyse") and "\n" not in message
    assert f"1e+300 at point {name!r}, frame 100" in message
    argv = [str(path), "--quiet"] + (["--stabilize", ",".join(stabilize)] if stabilize else [])
    assert offline_main(argv) == 2
    one_line_error(capsys.readouterr().err, path, f"point {name!r} has samples too large")
    assert stream_main(["calibrate", str(path), "-o", str(tmp_path / "m.npz")]) == 2
    one_line_error(capsys.readouterr().err, path, f"point {name!r} has samples too large")
    assert not (tmp_path / "m.npz").exists()


def test_a_linear_algebra_failure_names_the_file(monkeypatch):
    """Whatever else fails in numpy's linear algebra while learning becomes a TakeError naming the file."""
    import offline.analysis as analysis

    def broken(*args, **kwargs):
        raise np.linalg.LinAlgError("SVD did not converge")

    monkeypatch.setattr(analysis, "kabsch", broken)
    take = read_take(sample_path())
    with pytest.raises(
        TakeError,
        match=r"animface_cheeks_sample\.npz: learning failed numerically \(SVD did not "
        r"converge\); the largest sample is",
    ):
        learn(take, stabilize=REFS)


# ------------------------------------------------------------------------------------- both CLIs, as programs


@pytest.mark.slow
def test_both_programs_exit_2_with_one_line(calibrated, tmp_path):
    _, take, arrays, meta = calibrated
    bad = tampered(tmp_path / "bad.npz", arrays, meta, label=np.full(41, 99))
    for argv in (
        [sys.executable, "-m", "offline", str(take), "--model", str(bad)],
        [sys.executable, "-m", "stream", "run", "--model", str(bad), "--replay", str(take)],
    ):
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, proc.stderr
        errors = [line for line in proc.stderr.splitlines() if "error" in line]
        assert len(errors) == 1 and f"{bad}: damaged model file (label holds 99 at [0]" in errors[0], proc.stderr
        assert "Traceback" not in proc.stderr
