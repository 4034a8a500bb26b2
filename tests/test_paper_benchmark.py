"""`lanegraph bench paper --smoke`: the whole comparison pipeline on tiny settings."""

import json
import subprocess
import sys


def test_smoke_run_trains_evaluates_and_writes_the_results_document(tmp_path):
    doc = tmp_path / "docs" / "results.md"
    cmd = [sys.executable, "-m", "lanegraph", "bench", "paper", "--smoke", "--out", str(tmp_path / "run"), "--markdown",
           str(doc), "--json"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=1200)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout)
    assert set(out["evaluations"]) == {"STSU(1)", "PostMerge(3)", "STETR(3)", "Ours(1)", "Ours(3)"}
    assert all(0 <= e["M-F"] <= 1 for e in out["evaluations"].values())
    text = doc.read_text()
    assert "| STSU | 1 |" in text and "| Ours | 3 |" in text and "Smoke run" in text and "adding future frames" in text
    assert "Behind the numbers" in text and "| STETR | 3 |" in text
    assert "The whole run:" in text and out["seconds"]["total"] >= out["seconds"]["train"] > 0
    assert out["seconds"]["evaluate"] > 0 and out["seconds"]["speed"] > 0
    assert (tmp_path / "docs" / "img" / "ablation.png").stat().st_size > 10_000
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert len([k for k in results["evaluations"] if k.startswith("Ours(p")]) == 9
    # Rerunning finds every stage done and rewrites the same document.
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "training" not in res.stderr and "evaluating" not in res.stderr
