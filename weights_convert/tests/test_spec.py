"""docs/SPEC.md is the contract the code cites: every `SPEC n` / `SPEC n.m` citation in
the repository names a section that exists, and no file points outside the clone for it."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCANNED = ("src", "shaders", "tests", "examples", "weights_convert", "python", "web/src", "web/index.html",
           "scripts", "README.md", "demo/MODEL.md", "docs")
CITE = re.compile(r"SPEC (\d+(?:\.\d+)?(?:(?:, ?| and | ?/ ?)\d+(?:\.\d+)?)*)")


def sections():
    heads = re.findall(r"^#{2,3} (\d+(?:\.\d+)?)\.? ", (ROOT / "docs" / "SPEC.md").read_text(), flags=re.M)
    return set(heads)


def files():
    for name in SCANNED:
        p = ROOT / name
        if p.is_file():
            yield p
        elif p.is_dir():
            for f in p.rglob("*"):
                if f.is_file() and f.suffix in (".rs", ".py", ".wgsl", ".md", ".js", ".ts", ".html", ".sh", ".pyi") \
                        and "fixtures" not in f.parts and "target" not in f.parts:
                    yield f


def citations():
    for f in files():
        for i, line in enumerate(f.read_text(errors="replace").splitlines(), 1):
            for m in CITE.finditer(line):
                for n in re.split(r", ?| and | ?/ ?", m.group(1)):
                    yield f.relative_to(ROOT), i, n


def test_spec_has_its_numbered_sections():
    s = sections()
    assert {str(n) for n in range(1, 12)} <= s, sorted(s)
    assert {"5.1", "5.2", "5.3", "5.4", "6.1", "6.4", "9.2"} <= s


def test_every_citation_names_a_section():
    s = sections()
    found = list(citations())
    assert len(found) > 50, "the scan found too few citations: is the pattern right?"
    bad = [f"{f}:{i}: SPEC {n}" for f, i, n in found if n not in s]
    assert not bad, "citations of sections docs/SPEC.md does not have:\n" + "\n".join(bad)


def test_nothing_points_outside_the_clone_for_the_spec():
    bad = [f"{f.relative_to(ROOT)}:{i}" for f in files()
           for i, line in enumerate(f.read_text(errors="replace").splitlines(), 1) if "shared/" + "SPEC" in line]
    assert not bad, bad
