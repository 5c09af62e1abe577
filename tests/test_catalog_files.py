"""One bad user catalogue file never breaks, hangs or slows the catalogue (issue 23 item 10).

On fc3f2d4 a TOML nested 5,000 deep in ``$MPC_MUSCLE_MODELS`` gave "maximum recursion depth
exceeded" from every command, a FIFO named ``x.toml`` hung every command, a symlink to
``/dev/zero`` ran out of memory, and a 74 MB TOML took 27 s per parse, re-read on every
catalogue access. The hanging and memory cases run in a child process with a timeout and an
address-space limit, so a regression fails the test instead of hanging the machine.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings

import pytest

import mpc_muscle as mm
from mpc_muscle import catalog
from mpc_muscle.exceptions import CatalogError, CatalogWarning

GOOD = """
[[model]]
name = "{name}"
source = "my rig"
Ts = 0.1
input = {{ name = "u", unit = "V" }}
output = {{ name = "l", unit = "mm" }}
num = [0.2]
den = [1.0, -0.9]
"""

_CHILD = textwrap.dedent("""
    import resource, warnings
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))
    import mpc_muscle as mm
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        names = mm.catalog.names()
        g3 = mm.catalog.load("thesis-g3")
    print("my-ok" in names, "thesis-g3" in names, round(g3.dc_gain, 2))
    for x in w:
        print(x.category.__name__, x.message)
""")


def _in_child(folder) -> str:
    """Run the catalogue in a fresh interpreter on ``folder``; its output (fails on a hang)."""
    env = dict(os.environ, MPC_MUSCLE_MODELS=str(folder))
    try:
        done = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True,
                              text=True, timeout=90)
    except subprocess.TimeoutExpired:
        pytest.fail("the catalogue hung on the bad file (killed after 90 s)")
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.fixture
def parses(monkeypatch):
    """Sizes of the TOML texts the catalogue parses (``tomllib.load`` and ``loads``)."""
    sizes: list[int] = []
    real_loads = catalog.tomllib.loads

    def loads(s, **kw):
        sizes.append(len(s))
        return real_loads(s, **kw)

    def load(fh, **kw):
        b = fh.read()
        sizes.append(len(b))
        return real_loads(b.decode(), **kw)

    monkeypatch.setattr(catalog.tomllib, "loads", loads)
    monkeypatch.setattr(catalog.tomllib, "load", load)
    return sizes


@pytest.fixture
def user_dir(tmp_path, monkeypatch):
    (tmp_path / "ok.toml").write_text(GOOD.format(name="my-ok"))
    monkeypatch.setenv("MPC_MUSCLE_MODELS", str(tmp_path))
    return tmp_path


@pytest.mark.parametrize("body", [
    "x = " + "[" * 5000 + "]" * 5000 + "\n",
    "x = " + "{ a = " * 5000 + "1" + " }" * 5000 + "\n",
    "x = " + "[" * 40 + "]" * 40 + "\n",           # parses, but deeper than any entry needs
], ids=["arrays-5000", "tables-5000", "arrays-40"])
def test_a_deeply_nested_file_is_skipped_with_a_warning(user_dir, body):
    # fc3f2d4: 'maximum recursion depth exceeded' from every command
    (user_dir / "deep.toml").write_text(body)
    with pytest.warns(CatalogWarning, match=r"deep\.toml.*nested"):
        names = mm.catalog.names()
    assert "my-ok" in names
    assert "thesis-g3" in names
    with pytest.raises(CatalogError, match=r"deep\.toml.*nested"):
        mm.catalog.load_file(user_dir / "deep.toml")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs (POSIX)")
def test_a_fifo_named_toml_is_skipped_not_read(user_dir):
    # fc3f2d4: every command hung opening the FIFO
    os.mkfifo(user_dir / "x.toml")
    out = _in_child(user_dir)
    assert out.startswith("True True 8.29"), out
    assert "CatalogWarning" in out
    assert "x.toml" in out
    assert "not a regular file (a FIFO)" in out


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
def test_a_symlink_to_dev_zero_is_skipped_not_read(user_dir):
    # fc3f2d4: MemoryError (after reading /dev/zero until the memory was gone)
    (user_dir / "zero.toml").symlink_to("/dev/zero")
    out = _in_child(user_dir)
    assert out.startswith("True True 8.29"), out
    assert "zero.toml" in out
    assert "not a regular file (a character device)" in out


def test_a_file_above_the_size_limit_is_skipped_unparsed(user_dir, parses):
    # fc3f2d4: a 74 MB TOML took 27 s per parse, on every catalogue access
    big = user_dir / "big.toml"
    big.write_text("x = [" + ", ".join(["1.0"] * 400_000) + "]\n")     # 2 MB, valid TOML
    assert big.stat().st_size > 1 << 20
    with pytest.warns(CatalogWarning, match=r"big\.toml.*above the limit of 1048576 bytes"):
        assert "my-ok" in mm.catalog.names()
    assert parses
    assert max(parses) <= 1 << 20
    with pytest.raises(CatalogError, match=r"big\.toml.*limit"):
        mm.catalog.load_file(big)


def test_each_file_is_parsed_once_until_it_changes(user_dir, parses):
    # fc3f2d4: every catalogue access re-read and re-parsed every file
    mm.catalog.names()
    n_files = len(parses)                    # at most once each (the cache may hold them)
    for _ in range(5):
        mm.catalog.names()
        mm.catalog.load("my-ok")
    assert len(parses) == n_files, f"{len(parses) - n_files} parses by 10 more accesses"
    f = user_dir / "ok.toml"
    f.write_text(GOOD.format(name="my-new"))                  # changed: read again
    os.utime(f, ns=(f.stat().st_atime_ns, f.stat().st_mtime_ns + 10**9))
    assert "my-new" in mm.catalog.names()
    assert "my-ok" not in mm.catalog.names()
    assert len(parses) == n_files + 1


def test_a_bad_entry_is_skipped_and_its_neighbours_still_load(user_dir):
    # one malformed [[model]] table costs that entry only, with a warning naming file and entry
    (user_dir / "mixed.toml").write_text(GOOD.format(name="mix-good")
                                         + GOOD.format(name="mix-bad").replace("Ts = 0.1",
                                                                               "Ts = 'fast'"))
    with pytest.warns(CatalogWarning, match=r"mixed\.toml.*'mix-bad'.*Ts"):
        names = mm.catalog.names()
    assert "mix-good" in names
    assert "mix-bad" not in names
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CatalogWarning)
        assert mm.catalog.load("mix-good").dc_gain == pytest.approx(2.0)
    with pytest.raises(CatalogError, match=r"mixed\.toml.*'mix-bad'"):   # by path: strict
        mm.catalog.load_file(user_dir / "mixed.toml")


def test_a_file_that_is_not_utf8_names_itself(user_dir):
    (user_dir / "latin.toml").write_bytes(b'x = "caf\xe9"\n')
    with pytest.warns(CatalogWarning, match=r"latin\.toml.*UTF-8"):
        assert "my-ok" in mm.catalog.names()
