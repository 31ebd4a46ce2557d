"""tools/mutation.py keeps each module's verdicts in the repository (``tools/mutation_state/``) and gives them
back to a new checkout's work folder, in the form mutmut reads (mutmut itself is not needed here)."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location("mutation_tool", Path(__file__).parents[1] / "tools" / "mutation.py")
mutation = importlib.util.module_from_spec(_SPEC)
sys.modules["mutation_tool"] = mutation
_SPEC.loader.exec_module(mutation)

#: The keys of a mutmut 3.10 ``.py.meta`` file (``mutmut.mutation.data.SourceFileMutationData.save``).
META_KEYS = {"exit_code_by_key", "hash_by_function_name", "type_check_error_by_key", "durations_by_key",
             "estimated_durations_by_key", "source_span_by_key", "removed_span_by_key"}


@pytest.fixture
def tool(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """The tool with its work folder and kept state in a temporary folder, as mutmut "3.10.0"."""
    monkeypatch.setattr(mutation, "WORK", tmp_path / ".mutation")
    monkeypatch.setattr(mutation, "STATE", tmp_path / "state")
    monkeypatch.setattr(mutation, "_mutmut_version", lambda: "3.10.0")
    return mutation


def _work_folder(tool, name: str) -> dict:
    """A work folder as mutmut leaves it: two files' records, the statistics, and a cheaper run's record."""
    meta = {"exit_code_by_key": {"gmt_mpc.qp.base.x_f__mutmut_1": 1, "gmt_mpc.qp.base.x_f__mutmut_2": 0,
                                 "gmt_mpc.qp.base.x_f__mutmut_3": None},
            "hash_by_function_name": {"x_f": "abc"}, "type_check_error_by_key": {},
            "durations_by_key": {"gmt_mpc.qp.base.x_f__mutmut_1": 0.5},
            "estimated_durations_by_key": {"gmt_mpc.qp.base.x_f__mutmut_1": 0.4},
            "source_span_by_key": {"gmt_mpc.qp.base.x_f__mutmut_1": [1, 2, 3, 4]}, "removed_span_by_key": {}}
    mutants = tool.WORK / name / "mutants"
    for file in ("gmt_mpc/qp/base.py.meta", "gmt_mpc/qp/registry.py.meta"):
        (mutants / file).parent.mkdir(parents=True, exist_ok=True)
        (mutants / file).write_text(json.dumps(meta), encoding="utf-8")
    (mutants / "gmt_mpc" / "qp" / "base.py").write_text("# a mutated copy\n", encoding="utf-8")
    (mutants / "mutmut-stats.json").write_text('{"duration_by_test": {"t": 1.0}}', encoding="utf-8")
    (tool.WORK / name / tool.SKIP_SLOWER).write_text('{"gmt_mpc.qp.base.x_f__mutmut_1": 0.5}', encoding="utf-8")
    return meta


def test_a_new_checkout_gets_the_verdicts_back_in_mutmuts_form(tool) -> None:
    meta = _work_folder(tool, "qp")
    tool.save("qp")
    kept = tool.STATE / "qp"
    assert sorted(p.relative_to(kept).as_posix() for p in kept.rglob("*") if p.is_file()) == [
        "gmt_mpc/qp/base.py.meta", "gmt_mpc/qp/registry.py.meta", "mutmut-stats.json", "mutmut.json",
        "skip_slower.json"]
    # the mutated copies are not kept, nor the spans (mutmut writes them again when it makes the mutants)
    assert "source_span_by_key" not in json.loads((kept / "gmt_mpc/qp/base.py.meta").read_text(encoding="utf-8"))

    (tool.WORK / "qp").rename(tool.WORK / "old")  # a new checkout: no work folder
    assert tool.restore("qp")
    restored = json.loads((tool.WORK / "qp/mutants/gmt_mpc/qp/base.py.meta").read_text(encoding="utf-8"))
    assert set(restored) == META_KEYS  # mutmut's load asserts there is no other key
    assert {k: restored[k] for k in tool.KEPT} == {k: meta[k] for k in tool.KEPT}
    assert restored["source_span_by_key"] == {}
    assert not (tool.WORK / "qp/mutants/gmt_mpc/qp/base.py").exists()  # mutmut makes the mutants again
    for kept_file, work_file in (("mutmut-stats.json", "mutants/mutmut-stats.json"),
                                 ("skip_slower.json", "skip_slower.json")):
        assert (tool.WORK / "qp" / work_file).read_text() == (tool.WORK / "old" / work_file).read_text()
        assert (kept / kept_file).exists()


def test_a_work_folder_is_never_overwritten(tool) -> None:
    _work_folder(tool, "qp")
    tool.save("qp")
    record = tool.WORK / "qp/mutants/gmt_mpc/qp/base.py.meta"
    record.write_text('{"exit_code_by_key": {}}', encoding="utf-8")  # newer verdicts than the kept ones
    assert not tool.restore("qp")
    assert record.read_text(encoding="utf-8") == '{"exit_code_by_key": {}}'


def test_another_mutmut_versions_verdicts_are_not_restored(tool, monkeypatch, capsys) -> None:
    _work_folder(tool, "qp")
    tool.save("qp")
    (tool.WORK / "qp").rename(tool.WORK / "old")
    monkeypatch.setattr(tool, "_mutmut_version", lambda: "3.11.0")
    assert not tool.restore("qp")
    assert not (tool.WORK / "qp").exists()
    assert "mutmut 3.10.0's, this is 3.11.0: not restored" in capsys.readouterr().err


def test_saving_again_replaces_the_kept_state(tool) -> None:
    _work_folder(tool, "qp")
    tool.save("qp")
    (tool.WORK / "qp/mutants/gmt_mpc/qp/registry.py.meta").unlink()  # a file no longer mutated
    (tool.WORK / "qp" / tool.SKIP_SLOWER).unlink()  # every mutant tried again with every test
    tool.save("qp")
    kept = tool.STATE / "qp"
    assert not (kept / "gmt_mpc/qp/registry.py.meta").exists()
    assert not (kept / tool.SKIP_SLOWER).exists()
    assert not (tool.STATE / "qp.part").exists()


def test_nothing_to_save_or_restore(tool) -> None:
    tool.save("qp")  # never run
    assert not (tool.STATE / "qp").exists()
    assert not tool.restore("qp")


def test_a_patch_release_of_the_same_series_restores(tool, monkeypatch) -> None:
    _work_folder(tool, "qp")
    tool.save("qp")
    (tool.WORK / "qp").rename(tool.WORK / "old")
    monkeypatch.setattr(tool, "_mutmut_version", lambda: "3.10.2")
    assert tool.restore("qp")


def test_a_save_stopped_between_its_renames_loses_nothing(tool, monkeypatch) -> None:
    from pathlib import Path

    meta = _work_folder(tool, "qp")
    tool.save("qp")
    real = Path.rename

    def stop_at_the_new_state(self, target):
        if self.name == "qp.part":
            raise KeyboardInterrupt
        return real(self, target)

    monkeypatch.setattr(Path, "rename", stop_at_the_new_state)
    with pytest.raises(KeyboardInterrupt):
        tool.save("qp")
    monkeypatch.setattr(Path, "rename", real)
    assert not (tool.STATE / "qp").exists() and (tool.STATE / "qp.old").exists()
    (tool.WORK / "qp").rename(tool.WORK / "lost")  # a new checkout after the stopped save
    assert tool.restore("qp")
    restored = json.loads((tool.WORK / "qp/mutants/gmt_mpc/qp/base.py.meta").read_text(encoding="utf-8"))
    assert restored["exit_code_by_key"] == meta["exit_code_by_key"]
