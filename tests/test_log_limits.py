"""``read_log`` on hostile files: linear time, bounded memory, every refusal names file and reason.

Issue 23 item 12, on fc3f2d4: a 329 KB CSV with 20k columns took 34 s (a quadratic duplicate
check); a 2.6 KB v7.3 MAT asked for a 15 GiB array; a 25 MB CSV peaked at 590 MB; a quoted
field > 128 KB gave a raw ``_csv.Error``; a self-referencing v7.3 cell a ``RecursionError``
without the file name; a FIFO or /dev/zero "no such file"; UTF-16 "line 202 has 1 fields"; a
MAT with complex ``u`` and text ``l`` a log with no channels. The malformed files are built
here (h5py for v7.3, ``scipy.io.savemat`` for v5). Allocations that a regression would make
run under a lowered address-space limit, so they fail as ``MemoryError`` instead of
exhausting the machine.
"""

from __future__ import annotations

import contextlib
import os
import re
import resource
import time
import tracemalloc

import numpy as np
import pytest
import scipy.io

from mpc_muscle.exceptions import IdentificationError
from mpc_muscle.ident import read_log

h5py = pytest.importorskip("h5py")

MAT73_HEAD = (b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 "
              b"HDF5 schema 1.00 .").ljust(116) + bytes(8) + b"\x00\x02IM"


def _vm_size() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    raise OSError("no VmSize")


@contextlib.contextmanager
def _address_space(extra: int = 1 << 30):
    """Lower the soft address-space limit to what is mapped now + ``extra`` (restored after)."""
    if not os.path.exists("/proc/self/status"):
        pytest.skip("needs /proc/self/status (Linux) to bound the address space")
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (_vm_size() + extra, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _mat73(path, build):
    """An HDF5 file after MATLAB's 512-byte user block; ``build(f)`` adds the variables."""
    with h5py.File(path, "w", userblock_size=512) as f:
        build(f)
    with open(path, "r+b") as fh:
        fh.write(MAT73_HEAD)
    return path


def _cls(obj, name):
    obj.attrs["MATLAB_class"] = np.bytes_(name)
    return obj


def _signals(n=60):
    k = np.arange(n)
    return {"t": k * 0.1, "u": np.sin(0.3 * k) * 5, "l": 40 + 10 * np.cos(0.2 * k)}


def _refused(path, *reason):
    """``read_log(path)`` must raise a ValueError naming the file and every ``reason``."""
    with pytest.raises(ValueError, match=re.escape(str(path))) as info:
        read_log(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    for r in reason:
        assert re.search(r, msg), (r, msg)
    return msg


# -- time -----------------------------------------------------------------------------------
def test_a_csv_with_20k_columns_reads_in_linear_time(tmp_path):
    # fc3f2d4: 34 s for a 329 KB file (every column checked against every earlier one)
    n = 20_000
    head = ["t [s]", "u [V]", "l [mm]"] + [f"c{j}" for j in range(n)]
    rows = [[f"{0.1 * k:.1f}", "1", "2"] + ["0"] * n for k in range(8)]
    f = tmp_path / "wide.csv"
    f.write_text("\n".join(",".join(r) for r in [head, *rows]) + "\n")
    t0 = time.perf_counter()
    log = read_log(f)
    took = time.perf_counter() - t0
    assert log.t.size == 8
    assert set(log.channels) == {"command", "displacement"}
    assert took < 3.0, f"{took:.1f} s for {f.stat().st_size // 1000} kB"
    g = tmp_path / "dup.csv"                          # the duplicate check still works
    g.write_text(f.read_text().replace(f",c{n - 1}\n", ",C7\n", 1))
    t0 = time.perf_counter()
    _refused(g, r"duplicate column 'C7'")
    assert time.perf_counter() - t0 < 3.0


# -- memory ---------------------------------------------------------------------------------
# a 22 MB CSV written and read under tracemalloc, ~8 s: slow (the 20k-column and MAT-budget
# checks stay in the default suite)
@pytest.mark.slow
def test_a_large_csv_is_read_within_a_small_multiple_of_its_size(tmp_path):
    # fc3f2d4: a 25 MB CSV peaked at 590 MB (every cell a Python string at once)
    rng = np.random.default_rng(12)
    n = 200_000
    data = np.column_stack([np.arange(n) * 0.01, rng.uniform(-10, 10, n),
                            rng.uniform(0, 100, n), rng.uniform(0, 0.6, n),
                            rng.uniform(0, 5, n), rng.uniform(0, 5, n)])
    f = tmp_path / "big.csv"
    np.savetxt(f, data, delimiter=",", header="t [s],u [V],l [mm],p [MPa],q_in,q_out",
               comments="", fmt="%.17g")
    size = f.stat().st_size
    tracemalloc.start()
    try:
        log = read_log(f)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(log.channels["displacement"], data[:, 2])
    assert peak < 4 * size, f"peak {peak / 1e6:.0f} MB for a {size / 1e6:.0f} MB file"


def test_a_v73_mat_declaring_a_huge_array_is_refused_before_allocating(tmp_path):
    # fc3f2d4: a 2.6 KB file made read_log ask for a 15 GiB array
    def build(f):
        _cls(f.create_dataset("t", data=np.arange(60.0)[None, :] * 0.1), "double")
        ds = f.create_dataset("u", shape=(1, 2 ** 31), dtype="f8", chunks=(1, 1024),
                              compression="gzip", fillvalue=1.0)   # no chunk written
        _cls(ds, "double")

    f = _mat73(tmp_path / "bomb.mat", build)
    assert f.stat().st_size < 20_000
    tracemalloc.start()
    try:
        with _address_space():
            _refused(f, r"'u'", r"16 GiB|17179869184", r"file")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 50 << 20


def test_a_compressed_v5_mat_that_inflates_far_beyond_its_size_is_refused(tmp_path):
    # a zlib bomb: 200 MB of zeros in a ~200 kB file (read whole on fc3f2d4)
    f = tmp_path / "zeros.mat"
    n = 12_500_000
    scipy.io.savemat(f, {"Ts": 0.01, "u": np.zeros(n), "l": np.zeros(n)}, do_compression=True)
    assert f.stat().st_size < 1_000_000
    with _address_space():
        _refused(f, r"inflate", r"limit")


# -- messages -------------------------------------------------------------------------------
def test_a_quoted_field_above_the_csv_limit_names_file_and_line(tmp_path):
    # fc3f2d4: a raw _csv.Error traceback from the CLI
    f = tmp_path / "quoted.csv"
    rows = ["t [s],u [V],l [mm]"] + [f"{0.1 * k:.1f},1,2" for k in range(5)]
    rows.insert(3, '0.2,"' + "x" * 200_000 + '",2')
    f.write_text("\n".join(rows) + "\n")
    _refused(f, r"line 4", r"field")


def test_a_self_referencing_v73_cell_names_the_file(tmp_path):
    # fc3f2d4: RecursionError, no file name
    def build(f):
        _cls(f.create_dataset("t", data=np.arange(60.0)[None, :] * 0.1), "double")
        ds = _cls(f.create_dataset("c", shape=(1, 1), dtype=h5py.ref_dtype), "cell")
        ds[0, 0] = ds.ref                                 # the cell holds itself

    f = _mat73(tmp_path / "loop.mat", build)
    _refused(f, r"'c'", r"refers to itself|nested")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs (POSIX)")
@pytest.mark.parametrize("name", ["log.csv", "log.mat", "stem"])
def test_a_fifo_is_refused_as_not_a_regular_file(tmp_path, name):
    # fc3f2d4: "no such file" for a FIFO that is there
    p = tmp_path / name
    os.mkfifo(p)
    _refused(p, r"not a regular file \(a FIFO\)")


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
@pytest.mark.parametrize("name", ["zero.csv", "zero.mat"])
def test_dev_zero_is_refused_unread(tmp_path, name):
    # fc3f2d4: "no such file"; read, it would never end
    p = tmp_path / name
    p.symlink_to("/dev/zero")
    with _address_space():
        _refused(p, r"not a regular file \(a character device\)")
    _refused("/dev/zero", r"not a regular file")


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-8-sig", "utf-32"])
def test_a_utf16_log_reads_like_utf8(tmp_path, encoding):
    # fc3f2d4: UTF-16 (Excel's "Unicode text") gave "line 202 has 1 fields"
    s = _signals()
    text = "t [s]\tu [V]\tl [mm]\n" + "".join(
        f"{float(t)!r}\t{float(u)!r}\t{float(ll)!r}\n" for t, u, ll in zip(s["t"], s["u"], s["l"], strict=True))
    f = tmp_path / f"{encoding}.txt"
    f.write_bytes(text.encode(encoding))
    log = read_log(f)
    np.testing.assert_array_equal(log.channels["command"], s["u"])
    np.testing.assert_array_equal(log.channels["displacement"], s["l"])


def test_a_binary_file_is_refused_as_not_text(tmp_path):
    f = tmp_path / "image.csv"
    f.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 40)
    _refused(f, r"not a text log")


@pytest.mark.parametrize("version", ["v5", "v7.3"])
def test_a_mat_with_complex_u_and_text_l_is_refused_naming_them(tmp_path, version):
    # fc3f2d4: a log with no channels, no error
    s = _signals()
    f = tmp_path / f"odd-{version}.mat"
    if version == "v5":
        scipy.io.savemat(f, {"t": s["t"], "u": s["u"] * (1 + 1j), "l": "forty mm"})
    else:
        def build(h):
            _cls(h.create_dataset("t", data=s["t"][None, :]), "double")
            c = np.zeros((1, s["u"].size), dtype=[("real", "f8"), ("imag", "f8")])
            c["real"], c["imag"] = s["u"], s["u"]
            _cls(h.create_dataset("u", data=c), "double")
            _cls(h.create_dataset("l", data=np.array([[ord(ch)] for ch in "forty mm"],
                                                     dtype=np.uint16)), "char")
        _mat73(f, build)
    _refused(f, r"'u'", r"complex")
    with pytest.raises(ValueError, match=re.escape(str(f)) + r".*'l'.*text"):
        read_log(f, channels={"command": None})


def test_a_log_without_any_channel_is_refused_naming_the_columns(tmp_path):
    f = tmp_path / "foreign.csv"
    f.write_text("time [s],alpha,beta\n" + "".join(f"{0.1 * k:.1f},1,2\n" for k in range(5)))
    with pytest.raises(IdentificationError, match=r"foreign\.csv.*no channel.*alpha"):
        read_log(f)
