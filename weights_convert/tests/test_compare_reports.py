"""compare_reports.py: paired counts and crop distances of evaluate reports."""

import json
import math

import pytest

import compare_reports as cr


def rec(i, ok, rot=3.0, crop=None, bbox=(10.0, 20.0, 40.0, 20.0)):
    m = {"add_correct": ok, "rotation_error_deg": rot, "translation_error_cm": 1.0} if rot is not None else None
    r = {"index": i, "metrics": m, "bbox": list(bbox)}
    if crop is not None:
        r["crop"] = crop
    return r


def write(tmp_path, name, recs):
    p = tmp_path / name
    p.write_text(json.dumps({"records": recs}))
    return str(p)


def test_paired_counts_and_crop_bands(tmp_path, capsys):
    # The rule crop around (10, 20, 40, 20): side 48, centred on (30, 30) -> [6, 6, 48].
    assert cr.rule_crop([10.0, 20.0, 40.0, 20.0]) == pytest.approx([6.0, 6.0, 48.0])
    base = write(tmp_path, "a.json", [rec(0, True), rec(1, True), rec(2, False, 20.0), rec(3, False, None)])
    other = write(tmp_path, "b.json", [
        rec(0, True, 4.0, crop=[6.0, 6.0, 48.0]),             # exactly the rule crop
        rec(1, False, 12.0, crop=[6.0 + 3.0, 6.0, 48.0]),     # centre 6.25 % off
        rec(2, True, 8.0, crop=[6.0, 6.0, 48.0 * math.exp(0.2)]),  # side 22 % larger (and centre moved)
        rec(3, False, None),                                   # no pose, no crop
    ])
    gt = write(tmp_path, "gt.json", [rec(i, True) for i in range(4)])
    out = tmp_path / "cmp.json"
    assert cr.main([base, other, "--gt-crops", gt, "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    a, b = res
    assert (a["add"], a["rot10"], a["only_base"], a["only_this"]) == (2, 2, 0, 0)
    assert (b["add"], b["rot5"], b["rot10"], b["rot15"]) == (2, 1, 2, 3)
    assert (b["only_base"], b["only_this"]) == (1, 1)
    assert b["median_rot_deg"] == pytest.approx(10.0)  # 4, 8, 12, 999
    c = b["crop"]
    assert c["crops"] == 3 and c["within_5pct"] == 1
    assert [x["queries"] for x in c["bands"]] == [1, 0, 1, 1]
    assert [x["add_share"] for x in c["bands"]] == [1.0, None, 0.0, 1.0]
    assert a["crop"] is None
    assert "no crops recorded" in capsys.readouterr().out


def test_reports_over_other_queries_are_refused(tmp_path):
    a = write(tmp_path, "a.json", [rec(0, True), rec(1, True)])
    b = write(tmp_path, "b.json", [rec(0, True)])
    with pytest.raises(SystemExit, match="other queries"):
        cr.main([a, b])
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with pytest.raises(SystemExit, match="not an evaluate"):
        cr.main([str(bad)])
