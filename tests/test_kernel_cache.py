"""The kernels' cache is dropped when any kernel source changes (numba/numba#1833)."""

from __future__ import annotations

from bandsweep.kernels import STAMP, drop_stale_cache


def _package(tmp_path):
    package = tmp_path / "kernels"
    (package / "__pycache__").mkdir(parents=True)
    (package / "cell.py").write_text("def physics(): return 1\n")
    (package / "step.py").write_text("from cell import physics\n")
    return package


def _cached(package):
    cache = package / "__pycache__"
    for name in ("step.driver-10.py311.nbi", "step.driver-10.py311.1.nbc"):
        (cache / name).write_bytes(b"machine code")
    (cache / "step.cpython-311.pyc").write_bytes(b"bytecode")
    return cache


def test_an_edit_of_a_callee_drops_every_cached_kernel(tmp_path):
    package = _package(tmp_path)
    drop_stale_cache(package)  # first import: the stamp is written
    cache = _cached(package)
    assert not drop_stale_cache(package)  # nothing changed: the cache stays
    assert len(list(cache.glob("*.nb?"))) == 2
    # only the callee changes: Numba alone would keep step.py's cached driver
    (package / "cell.py").write_text("def physics(): return 2\n")
    assert drop_stale_cache(package)
    assert not list(cache.glob("*.nb?"))
    assert (cache / "step.cpython-311.pyc").exists()  # Python's own cache is not ours
    assert (cache / STAMP).exists() and not list(cache.glob(f".{STAMP}.*"))
    assert not drop_stale_cache(package)  # and the new stamp holds


def test_a_new_file_or_a_missing_stamp_drops_the_cache(tmp_path):
    package = _package(tmp_path)
    drop_stale_cache(package)
    cache = _cached(package)
    (package / "rows.py").write_text("\n")
    assert drop_stale_cache(package)
    _cached(package)
    (cache / STAMP).unlink()
    assert drop_stale_cache(package)


def test_a_cache_that_cannot_be_written_is_left_to_numba(tmp_path):
    # as where ``__pycache__`` cannot be made (a read-only install): no error, nothing touched
    package = tmp_path / "kernels"
    package.mkdir()
    (package / "cell.py").write_text("\n")
    (package / "__pycache__").write_bytes(b"not a directory")
    assert not drop_stale_cache(package)
    assert (package / "__pycache__").read_bytes() == b"not a directory"
