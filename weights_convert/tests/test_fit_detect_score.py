"""fit_detect_score.py: reading evaluate's candidate records, fitting, and the slot counts."""

import json

import numpy as np
import pytest

import fit_detect_score as fds


def cand(x, iou, tgt, kept, inl, colour, refined=False):
    f = {"kept": kept, "inliers": inl, "confidence": 2.0, "scale": 0.3, "fit": 1.0, "shift": 0.1,
         "spread": 1.0, "colour": colour}
    return {"refined": refined, "bbox": [x, 0.0, 10.0, 10.0], "iou": iou, "target_iou": tgt,
            "score": kept * inl, "features": f}


def query(rng, hidden):
    """Eight side-by-side candidates; the object's one (index `hidden`) scores
    lower than two distractors by kept x inliers but has the reference colours."""
    cs = []
    for i in range(8):
        obj = i == hidden
        kept = 0.2 if obj else (0.5 if i < 2 else rng.uniform(0.0, 0.1))
        cs.append(cand(20.0 * i, 0.7 if obj else 0.0, 0.8 if obj else 0.0, kept, 0.8, 0.9 if obj else 0.3))
    # The refined ones: the object's at IoU 0.7, a distractor with a higher score.
    cs += [cand(0.0, 0.0, 0.0, 0.5, 0.8, 0.3, True), cand(20.0 * hidden, 0.7, 0.7, 0.2, 0.8, 0.9, True)]
    return {"candidates": cs, "detect_iou": 0.0}


def test_fit_ranks_the_separating_feature_and_reads_both_file_kinds(tmp_path, capsys):
    rng = np.random.default_rng(0)
    recs = [query(rng, int(rng.integers(2, 8))) for _ in range(20)]
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"records": recs + [{"candidates": []}]}))
    journal = tmp_path / "r.json.journal.jsonl"
    journal.write_text("\n".join([json.dumps({"header": {}})] + [json.dumps({"record": r}) for r in recs]))
    a, b = fds.load([str(report)]), fds.load([str(journal)])
    assert len(a) == len(b) == 20 and a == b  # records without candidates are skipped
    first, refined, det = a[0]
    assert len(first) == 8 and len(refined) == 2 and det == 0.0
    # With refine = 2 the two distractors take the slots under the default score.
    c = first
    assert not fds.found(c, fds.refined_slots(c, fds.design(c)[:, 8], refine=2))
    assert fds.main(["--fit", str(report), "--check", str(journal), "--refine", "2"]) == 0
    out = capsys.readouterr().out
    assert "fit: 20 queries, 160 candidates, 20 point at the object" in out, out
    # The colour separates the object: the fitted score finds it in every query, the default in none.
    assert "object among the 2 refined: default score 0, fitted 20" in out, out
    # Among the refined ones, score x colour^a picks the object from a = 1 on.
    assert "a=0: 0, a=0.5: 0, a=1: 20" in out, out


def test_no_candidates_is_an_error(tmp_path):
    p = tmp_path / "r.json"
    p.write_text(json.dumps({"records": [{"candidates": []}]}))
    with pytest.raises(SystemExit, match="no detection candidates"):
        fds.main(["--fit", str(p), "--check", str(p)])


def refined(x, iou, kept, shift, correct, proposal=False):
    c = cand(x, iou, iou, kept, 0.8, 0.5, refined=True)
    c["features"]["shift"] = shift
    c["features"]["objectness"] = 0.3
    c["proposal"] = proposal
    c["metrics"] = {"add_correct": correct}
    return c


def test_picks_compare_the_rules_on_the_refined_candidates(tmp_path, capsys):
    # 1: a distractor off its crop's centre outscores the object (shift 0.5 against 0):
    #    the shipped pick misses, the best IoU and exp(-shift / s) find it and its correct pose.
    q1 = [refined(0.0, 0.0, 0.5, 0.5, False), refined(40.0, 0.7, 0.2, 0.0, True)]
    # 2: the shipped pick is right but its pose is wrong; the best-IoU crop's pose is wrong too.
    q2 = [refined(0.0, 0.6, 0.5, 0.0, False), refined(2.0, 0.8, 0.1, 0.0, False)]
    # 3: the map's box (a proposal) is on the object with a lower score.
    q3 = [refined(0.0, 0.0, 0.5, 0.0, False), refined(40.0, 0.9, 0.2, 0.0, True, proposal=True)]
    recs = [{"candidates": q, "detect_iou": q[0]["iou"]} for q in (q1, q2, q3)]
    p = tmp_path / "r.json"
    p.write_text(json.dumps({"records": recs}))
    rows = {name: (hit, add, n) for name, hit, add, n in fds.picks(fds.load([str(p)]))}
    assert rows["kept x inliers (shipped)"] == (1, 0, 3)
    assert rows["best IoU (oracle)"] == (3, 2, 3)
    assert rows["x exp(-shift / 0.2)"] == (2, 1, 3)
    assert rows["the map's box whenever there is one"] == (2, 1, 3)
    assert fds.main(["--picks", str(p)]) == 0
    out = capsys.readouterr().out
    assert "3 queries (3 with the refined candidates' pose metrics)" in out, out
    assert "| kept x inliers (shipped) | 1 of 3 | 0 of 3 |" in out, out
    # q1 and q3 missed with the object among the refined ones.
    assert "missed by the shipped detection: 2; a refined candidate on the object but not picked 2," in out, out
    grid = [cand(0.0, 0.6, 0.6, 0.1, 0.5, 0.5), cand(20.0, 0.0, 0.0, 0.1, 0.5, 0.5)]
    ref = [refined(20.0, 0.0, 0.5, 0.0, False)]
    assert fds.misses([(grid, ref, 0.0), (grid[1:], ref, 0.0), (grid, ref, 0.6)]) == {"refined": 0, "grid": 1, "none": 1}
    with pytest.raises(SystemExit):
        fds.main(["--picks", str(p), "--fit", str(p)])


def test_detection_split_by_the_ground_truth_box_pose(tmp_path, capsys):
    # Four detected queries: 0 and 1 posed well from their ground-truth boxes
    # (one detected), 2 posed 60 deg off (missed), 3 with no pose (missed);
    # query 4 has no ground-truth-box record.
    ref = [refined(0.0, 0.7, 0.5, 0.0, True)]
    det = [{"index": i, "candidates": ref, "detect_iou": d} for i, d in enumerate([0.8, 0.3, 0.1, 0.0, 0.9])]
    gt = [{"index": 0, "pose": {}, "metrics": {"rotation_error_deg": 3.0}},
          {"index": 1, "pose": {}, "metrics": {"rotation_error_deg": 14.9}},
          {"index": 2, "pose": {}, "metrics": {"rotation_error_deg": 60.0}},
          {"index": 3, "pose": None, "metrics": None, "failure": "pnp_failed"}]
    rows, unmatched = fds.by_gt_pose(det, gt)
    assert rows == {"under 15 deg": (1, 2), "15-45 deg": (0, 0), "45 deg or more": (0, 1), "no pose": (0, 1)}
    assert unmatched == 1
    d, g = tmp_path / "d.json", tmp_path / "g.json"
    d.write_text(json.dumps({"records": det}))
    g.write_text(json.dumps({"records": gt}))
    assert fds.main(["--picks", str(d), "--gt-boxes", str(g)]) == 0
    out = capsys.readouterr().out
    assert "| under 15 deg | 1 of 2 (50.0 %) |" in out, out
    assert "| 15-45 deg | 0 of 0 |" in out, out
    assert "1 detection records have no ground-truth-box record" in out, out
    with pytest.raises(SystemExit):
        fds.main(["--fit", str(d), "--check", str(d), "--gt-boxes", str(g)])
