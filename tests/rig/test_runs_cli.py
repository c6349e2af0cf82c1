"""``capsule-rig runs ...`` and the API read a true index: dead runners are reconciled first, and reading never creates a data folder."""

import csv
import io

import pytest

from rig.api.service import RigService
from rig.cli import main
from rig.data.store import RunStore
from tests.api.conftest import serve
from tests.rig.test_recording_store import killed_campaign

def test_runs_show_reconciles_a_killed_campaign_first(tmp_path, capsys):
    campaign_id = killed_campaign(tmp_path)
    assert main(["runs", "show", campaign_id, "--data", str(tmp_path)]) == 0
    shown = capsys.readouterr().out
    assert "state:     failed" in shown and "2 completed trial(s) recovered" in shown


def test_runs_export_reconciles_a_killed_campaign_first(tmp_path, capsys):
    campaign_id = killed_campaign(tmp_path)
    assert main(["runs", "export", campaign_id, "--data", str(tmp_path)]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert [int(r["trial"]) for r in rows] == [0, 1]


def test_the_api_reads_a_reconciled_index(tmp_path):
    data = tmp_path / "data"
    live = serve(RigService("sim", data))
    try:
        campaign_id = killed_campaign(data)
        with live.client() as client:
            listed = client.get("/campaigns").json()
            assert [(c["id"], c["state"]) for c in listed] == [(campaign_id, "failed")]
            detail = client.get(f"/campaigns/{campaign_id}").json()
            assert detail["state"] == "failed" and "recovered" in detail["message"]
    finally:
        live.stop()


@pytest.mark.parametrize("argv", [["runs", "list"], ["runs", "show", "20261213T120000Z-a-abcdef"],
                                  ["runs", "export", "20261213T120000Z-a-abcdef"]])
def test_reading_commands_never_create_a_data_folder(tmp_path, capsys, argv):
    typo = tmp_path / "rnus"
    assert main([*argv, "--data", str(typo)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "no data folder" in error and str(typo) in error
    assert not typo.exists()


def test_reading_a_folder_without_an_index_lists_nothing_and_leaves_it_untouched(tmp_path, capsys):
    assert main(["runs", "list", "--data", str(tmp_path)]) == 0
    assert "no campaigns" in capsys.readouterr().out
    assert main(["runs", "show", "20261213T120000Z-a-abcdef", "--data", str(tmp_path)]) == 2
    assert "no campaign" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_read_only_store_refuses_to_write(tmp_path):
    killed_campaign(tmp_path)
    with pytest.raises(FileNotFoundError, match="no data folder"):
        RunStore(tmp_path / "absent", create=False)
    assert not (tmp_path / "absent").exists()


def test_runs_compare_errors_are_one_line_with_exit_code_2(tmp_path, capsys):
    store = RunStore(tmp_path)
    row = store.create_campaign("20261216T120000Z-nothing-abcdef", "nothing", "sim", {}, 1)
    cases = [
        (["runs", "compare", "20261216T120000Z-unknown-abcdef"], "no campaign"),
        (["runs", "compare", row.id], "no recording"),
        (["runs", "compare", row.id, "--calibration", str(tmp_path / "missing.json")], "missing.json"),
    ]
    for argv, words in cases:
        capsys.readouterr()
        assert main([*argv, "--data", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("capsule-rig: error: ") and words in err and err.count("\n") == 1, err


def test_out_still_names_the_data_folder_with_a_deprecation_warning(tmp_path, capsys):
    assert main(["runs", "list", "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    assert "no campaigns" in captured.out and "--out for the data folder is deprecated; use --data" in captured.err
    assert main(["runs", "list", "--data", str(tmp_path), "--out", str(tmp_path / "other")]) == 2
    assert "name different data folders" in capsys.readouterr().err


def test_the_data_folder_is_capsule_rig_data_unless_given(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CAPSULE_RIG_DATA", str(tmp_path))
    assert main(["runs", "list"]) == 0
    assert f"no campaigns in {tmp_path}" in capsys.readouterr().out
