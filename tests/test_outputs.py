"""Report folders are complete or absent (crane_ctrl.outputs): checked before any run,
staged in a hidden sibling, swapped in whole; the earlier report survives failures."""

import errno
import os

import pytest

from crane_ctrl import outputs, report, sim

FAST = ["--only", "s2_up", "--duration", "0.2", "--no-plots", "--jobs", "1", "--quiet"]


def _error(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        sim.main(argv)
    assert exc.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def _leftovers(parent):
    return [p.name for p in parent.iterdir() if p.name.startswith(".")]


@pytest.fixture
def old_report(tmp_path):
    out = tmp_path / "rep"
    assert sim.main(FAST + ["--out", str(out), "--seed", "1"]) == 0
    assert (out / outputs.MARKER).exists() and (out / "report.md").exists()
    return out


def test_rerun_replaces_the_report_as_a_whole(old_report):
    stale = old_report / "csv" / "stale_run.csv"
    stale.write_text("t\n0\n")
    assert sim.main(FAST + ["--out", str(old_report), "--seed", "2"]) == 0
    assert not stale.exists()
    assert '"seed": 2' in (old_report / "results.json").read_text()
    assert _leftovers(old_report.parent) == []


def test_interrupt_keeps_the_earlier_report(old_report, monkeypatch):
    before = {p: p.read_bytes() for p in old_report.rglob("*") if p.is_file()}

    def interrupted(jobs, cfg, out, n_workers, quiet=False, previous=None, side_tasks=(),
                    plans=None):
        (out / "csv").mkdir()
        (out / "csv" / "half_written.csv").write_text("t\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(sim, "_run_jobs", interrupted)
    with pytest.raises(KeyboardInterrupt):
        sim.main(FAST + ["--out", str(old_report), "--seed", "3"])
    after = {p: p.read_bytes() for p in old_report.rglob("*") if p.is_file()}
    assert after == before
    assert _leftovers(old_report.parent) == []


def test_full_disk_is_one_line_and_keeps_the_earlier_report(old_report, monkeypatch, capsys):
    before = (old_report / "report.md").read_bytes()

    def full(data, path):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(report, "write_json", full)
    msg = _error(capsys, FAST + ["--out", str(old_report), "--seed", "4"])
    assert "No space left on device" in msg and "earlier output is kept" in msg
    assert (old_report / "report.md").read_bytes() == before
    assert _leftovers(old_report.parent) == []


@pytest.mark.parametrize("make, expect", [
    (lambda d: "", "--out is empty"),
    (lambda d: str(d / "a_file"), "is a file"),
    (lambda d: str(d / "a_file" / "sub"), "cannot be created"),
    (lambda d: str(d / "foreign"), "not written by crane-hinf"),
    (lambda d: str(d / "dir_report"), "not written by crane-hinf"),  # report.md a folder
    (lambda d: str(outputs._PACKAGE / "data" / "rep"), "inside the crane_ctrl package"),
])
def test_bad_out_is_refused_before_any_run(tmp_path, capsys, monkeypatch, make, expect):
    (tmp_path / "a_file").write_text("keep me")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "thesis.tex").write_text("keep me too")
    (tmp_path / "dir_report" / "report.md").mkdir(parents=True)
    monkeypatch.setattr(sim, "_run_jobs", lambda *a, **k: pytest.fail("a run started"))
    msg = _error(capsys, FAST + ["--out", make(tmp_path)])
    assert expect in msg
    assert (tmp_path / "a_file").read_text() == "keep me"
    assert (tmp_path / "foreign" / "thesis.tex").read_text() == "keep me too"


def test_read_only_parent_is_refused(tmp_path, capsys, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    if os.geteuid() == 0:  # root writes anyway: make the permission check see 0o555
        real = os.access
        monkeypatch.setattr(outputs.os, "access", lambda p, mode: False if str(p) == str(ro)
                            else real(p, mode))
    try:
        assert "read-only" in _error(capsys, FAST + ["--out", str(ro / "rep")])
    finally:
        ro.chmod(0o755)
