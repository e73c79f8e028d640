"""Output files are written only as regular files: a link, a folder, a device or a FIFO at an output path is
refused (nothing replaced, nothing written through), and a study folder whose sub-folder is a symbolic link out
of it is refused."""

from __future__ import annotations

import os
import stat

import pytest

from nurbs_env._safe_files import UnsafeOutputError, atomic_write_bytes, check_regular
from nurbs_env.cli import main
from nurbs_env.study.store import StudyError, StudyStore

needs_fifo = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="POSIX FIFOs")


def _hostile_paths(tmp_path):
    """{what: path} of things an output must never replace (the FIFO and device where the OS allows)."""
    target = tmp_path / "elsewhere.txt"
    target.write_text("keep")
    out = {"a symbolic link": tmp_path / "link.png", "a folder": tmp_path / "folder.png"}
    out["a symbolic link"].symlink_to(target)
    out["a folder"].mkdir()
    if hasattr(os, "mkfifo"):
        out["a FIFO"] = tmp_path / "fifo.png"
        os.mkfifo(out["a FIFO"])
    if hasattr(os, "getuid") and os.getuid() == 0:  # a copy of /dev/null: only root may make one
        out["a character device"] = tmp_path / "null.png"
        os.mknod(out["a character device"], 0o666 | stat.S_IFCHR, os.stat("/dev/null").st_rdev)
    return out, target


def test_only_a_missing_path_or_a_regular_file_is_replaced(tmp_path):
    hostile, target = _hostile_paths(tmp_path)
    for what, path in hostile.items():
        before = os.lstat(path)
        with pytest.raises(UnsafeOutputError, match=f"is {what}, not a regular file; refused") as info:
            atomic_write_bytes(path, b"data")
        assert info.value.filename == os.fspath(path)
        after = os.lstat(path)
        assert (after.st_mode, after.st_ino) == (before.st_mode, before.st_ino), what  # the same thing, untouched
    assert target.read_text() == "keep"  # nothing written through the link
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([target.name] + [p.name for p in hostile.values()])
    fresh, regular = tmp_path / "new.bin", tmp_path / "old.bin"
    regular.write_bytes(b"old")
    for path in (fresh, regular):
        assert check_regular(path) == path
        atomic_write_bytes(path, b"new")
        assert path.read_bytes() == b"new" and stat.S_ISREG(os.lstat(path).st_mode)


def test_figures_and_animations_refuse_a_special_file(tmp_path):
    pytest.importorskip("matplotlib")
    from nurbs_env.study import figures

    hostile, target = _hostile_paths(tmp_path)
    fig = figures._figure(2.0, 2.0)
    for what, path in hostile.items():
        with pytest.raises(UnsafeOutputError, match=f"is {what}"):
            figures._save(fig, path)
    assert target.read_text() == "keep"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left
    assert figures._save(fig, tmp_path / "ok.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("flag", ["--figure", "--animate"])
def test_evaluate_refuses_a_special_output_before_evaluating(tmp_path, capsys, flag, monkeypatch):
    hostile, _ = _hostile_paths(tmp_path)
    import nurbs_env.problem

    def no_problem(*args, **kwargs):
        raise AssertionError("the problem was built before the output path was checked")

    monkeypatch.setattr(nurbs_env.problem, "PathProblem", no_problem)
    for what, path in hostile.items():
        if what == "a folder" and flag == "--figure":
            continue  # named as a directory by its own check
        extra = [] if flag == "--figure" else ["--figure", str(tmp_path / "f.png")]
        assert main(["evaluate", "--weights", "1,2", flag, str(path), *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{flag}: {path} is {what}, not a regular file; refused" in err
    assert main(["evaluate", "--weights", "1,2", "--figure", str(tmp_path / "f.png"), "--animate",
                 str(tmp_path / "a.gif"), "--fps", "0"]) == 2
    assert "--fps must be >= 1; got 0" in capsys.readouterr().err


def test_a_study_sub_folder_linked_out_of_the_study_is_refused(tmp_path):
    root, elsewhere = tmp_path / "study", tmp_path / "elsewhere"
    elsewhere.mkdir()
    store = StudyStore.create_or_open(root, "compare", {"a": 1})
    (root / "figures").symlink_to(elsewhere, target_is_directory=True)
    for opening in (lambda: StudyStore.load(root), lambda: StudyStore.create_or_open(root, "compare", {"a": 1})):
        with pytest.raises(StudyError, match=r"figures' is a symbolic link out of the study folder"):
            opening()
    (root / "figures").unlink()
    (root / "figures").symlink_to(root / "runs", target_is_directory=True)  # a link inside is no threat
    assert StudyStore.load(root).config == store.config
    (root / "figures").unlink()
    (root / "runs").rename(root / "runs-old")
    (root / "runs").symlink_to(elsewhere / "missing")  # dangling, out of the folder
    with pytest.raises(StudyError, match=r"runs' is a symbolic link out"):
        StudyStore.load(root)
    assert not any(elsewhere.iterdir())


def test_a_compression_bomb_npz_is_refused_before_decompressing(tmp_path, monkeypatch):
    import numpy as np

    from nurbs_env.study import store as store_module
    from nurbs_env.study.store import CorruptStoreError

    store = StudyStore.create_or_open(tmp_path / "study", "compare", {"a": 1})
    store.write_run({"key": "k", "status": "ok"}, {"small": np.zeros(3), "big": np.zeros(1000)})
    assert set(store.read_arrays("k")) == {"small", "big"}
    assert list(store.read_arrays("k", ["small", "absent"])) == ["small"]
    monkeypatch.setattr(store_module, "MAX_ARRAY_BYTES", 4000)  # 'big' states 8,128 bytes decompressed
    assert list(store.read_arrays("k", ["small"])) == ["small"]  # only the named arrays count
    with pytest.raises(CorruptStoreError, match=r"k.npz holds 8,\d+ bytes of arrays once decompressed, more than "
                       r"the 4,000 a run may store; not read"):
        store.read_arrays("k")


def test_a_suite_study_with_its_scenarios_folder_linked_out_writes_nothing_there(tmp_path):
    from nurbs_env.study import compare

    root, elsewhere = tmp_path / "study", tmp_path / "elsewhere"
    root.mkdir()
    elsewhere.mkdir()
    (root / "scenarios").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(StudyError, match=r"scenarios' is a symbolic link out of the study folder"):
        compare.scenario_files({"suite": {"name": "small-v1"}}, root)
    assert not any(elsewhere.iterdir())
