"""The ahead-of-time build's integrity (fourws_gym.compiled.aot): a module is loaded only where its
content hash is the one its record gives, and a record that is not one is refused with a
reason; either way numba's dispatchers serve, and one line on stderr says why.

A damaged module (truncated, a constant or an instruction changed) could crash the process
that maps it: those cases run in a subprocess."""

import json
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from test_aot import build_dir  # noqa: F401  (the fixture: modules built from these sources)

import fourws_gym  # noqa: F401  (registers the envs)
from fourws_gym.compiled import aot
from fourws_gym.envs import task

SUFFIX = aot.EXTENSION_SUFFIXES[0]


def _status(monkeypatch, folder):
    """aot's status with the record ``folder``/_aot.json (loaded anew)."""
    monkeypatch.setattr(aot, "STAMP", Path(folder) / aot.STAMP.name)
    monkeypatch.setattr(aot, "_STATE", {})
    return aot.status()


def _record(modules):
    return {**aot.record(), "modules": modules}


NOT_IN_USE = "ahead-of-time compiled entries not in use: "
BAD = "invalid record _aot.json"
RULE = 'must map each module\'s name to {"file": its file name, "sha256": its hash}'
OK_MODULE = {"file": "_aot" + SUFFIX, "sha256": "0" * 64}


def _bad_entry(record):  # (a module entry without a plain file name of its own, or a hash)
    return f'{BAD} ("modules" {RULE}; got _aot: {record["modules"]["_aot"]!r:.120})'


@pytest.mark.parametrize("record, why", [
    ([], f"{BAD} (a JSON list, not an object)"),
    ("x", f"{BAD} (a JSON str, not an object)"),
    (5, f"{BAD} (a JSON int, not an object)"),
    ({}, f'{BAD} (no "modules": the modules built and their content hashes; `pip install -e '
         '.` rebuilds it)'),
    ({"modules": 5}, f'{BAD} ("modules" {RULE}, of _aot and _aot_wide; got 5)'),
    ({"modules": ["_aot"]}, f"{BAD} (\"modules\" {RULE}; got the names alone, ['_aot'], as a "
                            "record from before content hashes: `pip install -e .` rebuilds it)"),
    ({"modules": [5]}, f'{BAD} ("modules" {RULE}, of _aot and _aot_wide; got [5])'),
    ({"modules": {"_aot": OK_MODULE, "_aot_x": OK_MODULE}},
     lambda r: f'{BAD} ("modules" {RULE}, of _aot and _aot_wide; got {r["modules"]!r:.80})'),
    ({"modules": {}}, f'{BAD} ("modules" {RULE}, of _aot and _aot_wide; got {{}})'),
    ({"modules": {"_aot": 5}}, f'{BAD} ("modules" {RULE}; got _aot: 5)'),
    ({"modules": {"_aot": {**OK_MODULE, "file": "../_aot" + SUFFIX}}}, _bad_entry),
    ({"modules": {"_aot": {**OK_MODULE, "file": "_aot_wide" + SUFFIX}}}, _bad_entry),
    ({"modules": {"_aot": {**OK_MODULE, "file": "_aot.txt"}}}, _bad_entry),
    ({"modules": {"_aot": {**OK_MODULE, "sha256": "Z" * 64}}}, _bad_entry),
    ({"modules": {"_aot": {**OK_MODULE, "sha256": 7}}}, _bad_entry),
])  # fmt: skip
def test_a_record_that_is_not_one_is_refused(monkeypatch, tmp_path, capsys, record, why):
    if isinstance(record, dict):  # (the fields of this process's record, and these)
        record = {**aot.record(), **record}
    why = why(record) if callable(why) else why
    (tmp_path / aot.STAMP.name).write_text(json.dumps(record))
    status = _status(monkeypatch, tmp_path)
    assert status == f"{NOT_IN_USE}{why}; numba compiles them"
    assert capsys.readouterr().err == f"fourws-gym: {status}\n"  # (one line, once)
    assert aot.entry(task.env_step_info_mf) is task.env_step_info_mf
    assert aot.status() == status and capsys.readouterr().err == ""
    env = gym.make("FourWS-Curve-v0")  # the first step: numba's entry
    env.reset(seed=0)
    assert np.all(np.isfinite(env.step(np.zeros(2, np.float32))[0]))


def test_a_record_of_other_sources_is_not_read_further(monkeypatch, tmp_path, capsys):
    """A build of other sources (an edit since the install, say) is not in use, whatever its
    modules: said by status, without a line on stderr (nothing is damaged)."""
    other = {**aot.record(), "exports": "0" * 64, "modules": 5}
    (tmp_path / aot.STAMP.name).write_text(json.dumps(other))
    assert _status(monkeypatch, tmp_path) == (
        f"{NOT_IN_USE}built from other exports than this process's (`pip install -e .` "
        "rebuilds it); numba compiles them")  # fmt: skip
    assert capsys.readouterr().err == ""


def test_a_record_that_is_not_json_is_refused(monkeypatch, tmp_path, capsys):
    (tmp_path / aot.STAMP.name).write_text('{"modules": ')
    assert _status(monkeypatch, tmp_path).startswith(
        f"{NOT_IN_USE}{BAD} (not JSON: Expecting value: line 1 column 13")
    assert capsys.readouterr().err.count("\n") == 1


def test_a_module_is_loaded_only_where_its_hash_is_its_records(monkeypatch, tmp_path, capsys):
    """Checked before it is loaded: a file that is no module at all, with another hash than
    the record's, is refused for its hash (were it loaded, it would not load)."""
    module = tmp_path / ("_aot" + SUFFIX)
    module.write_bytes(b"\x7fELF not a module")
    recorded = "ab" * 32
    (tmp_path / aot.STAMP.name).write_text(json.dumps(_record(
        {"_aot": {"file": module.name, "sha256": recorded}})))  # fmt: skip
    got = aot.digest(module)
    assert _status(monkeypatch, tmp_path) == (
        f"{NOT_IN_USE}{module.name} does not match its record (_aot.json: sha256 "
        f"{recorded[:12]}..., the file {got[:12]}...): changed since the build; numba compiles "
        "them")  # fmt: skip
    assert capsys.readouterr().err.count("\n") == 1
    assert aot.entry(task.env_step_batch_mf) is task.env_step_batch_mf
    module.unlink()
    assert _status(monkeypatch, tmp_path) == (
        f"{NOT_IN_USE}{module.name} does not read (No such file or directory); numba "
        "compiles them")  # fmt: skip
    (tmp_path / aot.STAMP.name).write_text(json.dumps(_record(
        {"_aot": {"file": module.name, "sha256": got}})))  # fmt: skip
    module.write_bytes(b"\x7fELF not a module")  # (its hash: it loads, and does not load)
    assert _status(monkeypatch, tmp_path).startswith(f"{NOT_IN_USE}a module does not load (")


def _section(data: bytes, name: str) -> tuple[int, int]:
    """(offset, size) of the ELF64 section ``name`` of the file ``data``."""
    shoff = struct.unpack_from("<Q", data, 0x28)[0]
    entsize, count, strndx = struct.unpack_from("<HHH", data, 0x3A)

    def header(i):
        n, _, _, _, off, size = struct.unpack_from("<IIQQQQ", data, shoff + i * entsize)
        return n, off, size

    names = header(strndx)[1]
    for i in range(count):
        n, off, size = header(i)
        if data[names + n : data.index(b"\0", names + n)].decode() == name:
            return off, size
    raise LookupError(name)


def _truncated(data):
    return data[: len(data) // 2]


def _rodata_changed(data):  # (one byte of a constant)
    off, size = _section(data, ".rodata")
    i = off + size // 2
    return data[:i] + bytes([data[i] ^ 0x01]) + data[i + 1 :]


def _text_nopped(data):  # (the first 64 bytes of the machine code)
    off, _ = _section(data, ".text")
    return data[:off] + b"\x90" * 64 + data[off + 64 :]


PROBE = """
import sys
from pathlib import Path
import gymnasium as gym
import numpy as np
import fourws_gym
from fourws_gym.compiled import aot
aot.STAMP = Path(sys.argv[1]) / aot.STAMP.name
print(aot.status())
env = gym.make("FourWS-CurveRandom-v0")
env.reset(seed=1)
for _ in range(20):
    obs = env.step(np.full(2, 0.3, np.float32))[0]
print(type(env.unwrapped.compiled_entries()["reset"]).__name__, bool(np.isfinite(obs).all()))
"""


@pytest.mark.parametrize("damage", [None, _truncated, _rodata_changed, _text_nopped])
def test_a_damaged_module_is_not_loaded(build_dir, tmp_path, damage):  # noqa: F811
    """In a subprocess: a module truncated, with a constant changed or its code overwritten
    since the build is refused before it is mapped (no crash), numba's entries serve, one
    line says why; the intact copy of the same build loads (None)."""
    for f in build_dir.iterdir():
        shutil.copy(f, tmp_path / f.name)
    record = json.loads((tmp_path / aot.STAMP.name).read_text())
    name = aot.WIDE if aot.WIDE in record["modules"] else aot.MODULE
    target = tmp_path / record["modules"][name]["file"]
    if damage is not None:
        data = target.read_bytes()
        target.write_bytes(damage(data))
        assert target.read_bytes() != data
    done = subprocess.run([sys.executable, "-c", PROBE, str(tmp_path)], capture_output=True,
                          text=True, timeout=600, env={**os.environ, "FOURWS_AOT": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
    status, entry = done.stdout.splitlines()
    if damage is None:
        assert status.startswith("ahead-of-time compiled entries in use")
        assert entry == "builtin_function_or_method True"
        assert "ahead-of-time" not in done.stderr
        return
    got = aot.digest(target)
    why = (f"{target.name} does not match its record (_aot.json: sha256 "
           f"{record['modules'][name]['sha256'][:12]}..., the file {got[:12]}...): changed "
           "since the build")  # fmt: skip
    assert status == f"{NOT_IN_USE}{why}; numba compiles them"
    assert entry == "CPUDispatcher True"
    lines = done.stderr.splitlines()  # (and, where numba's cache lacks it, the compile's)
    assert [s for s in lines if "ahead-of-time" in s] == [f"fourws-gym: {status}"]
    assert "Traceback" not in done.stderr
