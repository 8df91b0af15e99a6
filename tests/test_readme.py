"""The README runs as written: every code block, in order, in one directory holding a fresh
checkout's bundled files (robots/, trajectories/), so its examples cannot rot.

How each block is run (its fence's language):
- `bash`: the block as one bash script (`set -e`: every command must succeed), with the
  interpreter's `bin` first on PATH, so `ejnea` and `python` are the installed ones.
- `python`: the block as one script.
- `yaml`: a block whose first line is a comment naming a file (`# manifest.yaml: ...`)
  is written to that file, for the blocks after it; any other is a robot or trajectory
  spec, written to robots/ (where a URDF spec's relative `urdf` points) and checked with
  `ejnea validate`.
- `text`: a synopsis or an illustration, not run.
- An indented block (four spaces) is what a command prints: every one of its lines must
  be a line that the blocks run before it printed.  So is a comment line of its own in a
  bash block that starts `# wrote `, `# error: ` or `# warning: `: a line that its block
  printed (on stdout or stderr).  In either, `< X` stands for a number printed there that
  is at most X: a figure at the level of rounding, which differs from machine to machine.
- An HTML comment right before a block, `<!-- readme-test: skip (REASON) -->`, keeps the
  block from being run; the reason is required and the skipped blocks are listed below
  (SKIPPED).  `<!-- readme-test: ci (...) -->` marks the Quick start: .ci/run runs those
  lines as written (checked here), and here their `ejnea` commands run (the `pip install`
  before them is the environment this test runs in, `python -m pytest` the suite itself).
A block of another language fails the test: it must be made runnable or marked.
"""
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT, shown

README = ROOT / "README.md"
MARKER = re.compile(r"<!-- readme-test: (skip|ci) \((.+)\) -->")
SKIPPED = {                      # the blocks not run, by the first words of their reason
    "a form to fill in",
    "fragments of a robot spec and a trajectory spec",
    "a fragment of a robot spec",
    "the test suite itself",
}
TIMEOUT = 300


def blocks(text):
    """(kind, language, body, marker, reason, line) of every code block in README order;
    kind 'fenced' or 'indented' (four spaces, after a blank line, outside fences)."""
    lines = text.splitlines()
    out, i = [], 0
    while i < len(lines):
        line = lines[i]
        fence = re.match(r"^```(\S*)\s*$", line)
        if fence:
            j = i + 1
            while not lines[j].startswith("```"):
                j += 1
            prev = lines[i - 1] if i else ""
            m = MARKER.match(prev)
            out.append(("fenced", fence.group(1), "\n".join(lines[i + 1:j]) + "\n",
                        m.group(1) if m else None, m.group(2) if m else None, i + 1))
            i = j + 1
            continue
        if line.startswith("    ") and line.strip() and (i == 0 or not lines[i - 1].strip()):
            j = i
            while j < len(lines) and lines[j].startswith("    "):
                j += 1
            out.append(("indented", "", "\n".join(x[4:] for x in lines[i:j]), None, None, i + 1))
            i = j
            continue
        i += 1
    return out


def fresh_checkout(dest: Path):
    """The bundled files a clone has: git's list of them when this is a checkout, else
    the two directories."""
    try:
        files = subprocess.run(["git", "ls-files", "robots", "trajectories"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        files = []
    if not files:
        files = [str(p.relative_to(ROOT)) for d in ("robots", "trajectories")
                 for p in (ROOT / d).rglob("*") if p.is_file()]
    for f in files:
        (dest / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, dest / f)


def test_markers_are_known_and_rare():
    found = [(marker, reason) for _, _, _, marker, reason, _ in blocks(README.read_text())
             if marker]
    assert [m for m, _ in found].count("ci") == 1
    reasons = [r for m, r in found if m == "skip"]
    assert sorted(next(s for s in SKIPPED if r.startswith(s)) for r in reasons) == sorted(SKIPPED)


def test_every_readme_block_runs_as_written(tmp_path):
    fresh_checkout(tmp_path)
    env = dict(os.environ)
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    printed = []            # the lines every block run so far printed

    def sh(script, what):
        r = subprocess.run(["bash", "-c", "set -e\n" + script], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=TIMEOUT)
        assert r.returncode == 0, f"{what} failed ({r.returncode}):\n{script}\n{r.stdout}\n{r.stderr}"
        assert "Traceback" not in r.stderr, r.stderr
        printed.extend(r.stdout.splitlines())
        said = r.stdout.splitlines() + r.stderr.splitlines()
        for line in script.splitlines():
            if line.startswith(("# wrote ", "# error: ", "# warning: ")):
                assert shown(line[2:], said), f"{what}: the block did not print\n{line[2:]}"

    ran = 0
    for kind, lang, body, marker, reason, line in blocks(README.read_text()):
        what = f"README.md line {line} ({lang or kind})"
        if marker == "skip":
            assert reason.strip(), what
            continue
        if marker == "ci":
            ci = (ROOT / ".ci" / "run").read_text().splitlines()
            commands = [c for c in body.splitlines() if c.strip() and not c.startswith("#")]
            for c in commands:
                assert c in ci, f"{what}: .ci/run does not run {c!r} as written"
                for part in c.split(" && "):
                    if part.startswith("ejnea "):
                        sh(part, what)
            ran += 1
            continue
        if kind == "indented":
            for out in body.splitlines():
                assert shown(out, printed), f"{what}: no command above printed\n{out}"
            continue
        if lang in ("bash", "sh"):
            sh(body, what)
        elif lang == "python":
            script = tmp_path / f"readme_{line}.py"
            script.write_text(body)
            sh(f"python {script.name}", what)
        elif lang == "yaml":
            named = re.match(r"#\s*(\S+\.yaml)\b", body)
            if named:
                (tmp_path / named.group(1)).write_text(body)
            else:
                spec = tmp_path / "robots" / f"readme_{line}.yaml"
                spec.write_text(body)
                sh(f"ejnea validate robots/{spec.name}", what)
        elif lang == "text":
            continue
        else:
            pytest.fail(f"{what}: a block in {lang or 'no language'}: make it runnable "
                        "(bash, python, yaml) or mark it (see this test's docstring)")
        ran += 1
    assert ran >= 14
