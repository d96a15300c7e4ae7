"""The README's numbers come from committed result files, and its links and the docs' links resolve."""

import json
import os
import re

ROOT = os.path.join(os.path.dirname(__file__), "..")
README = os.path.join(ROOT, "README.md")
RESULTS = os.path.join(ROOT, "benchmarks", "results")


def _readme() -> str:
    with open(README, encoding="utf-8") as f:
        return f.read()


def _numbers(text: str) -> list[float]:
    return [float(x.replace("−", "-")) for x in re.findall(r"[−-]?\d+(?:\.\d+)?", text)]


def test_readme_is_short():
    assert os.path.getsize(README) <= 8000


def test_default_run_numbers_are_the_committed_run():
    text = _readme()
    scores = re.search(r"the learner scores\s+([^(]+?)\s+after", text.replace("\n", " "))
    assert scores, "the README quotes the default run's learner scores"
    with open(os.path.join(RESULTS, "default_run", "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f]
    assert _numbers(scores.group(1)) == [round(r["learner_return"], 1) for r in rows]
    supervisor = re.search(r"its\s+supervisor\s+([−-]\d+\.\d)", text)
    assert float(supervisor.group(1).replace("−", "-")) == round(rows[-1]["supervisor_return"], 1)
    with open(os.path.join(RESULTS, "default_run", "compile.json")) as f:
        ready = json.load(f)["ready"]
    started = re.search(r"first iteration\s+started after (\d+) s and the iterations took (\d+) s", text)
    assert int(started.group(1)) == round(ready)
    with open(os.path.join(RESULTS, "default_run", "summary.json")) as f:
        assert int(started.group(2)) == round(json.load(f)["train_seconds"])


def test_table1_rows_are_the_committed_table():
    """Each README row (task, learner) quotes the committed table's learner / supervisor / PETS."""
    with open(os.path.join(RESULTS, "table1_3_seeds", "table1.md"), encoding="utf-8") as f:
        table = f.read()
    committed = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 8 and cells[0] in ("reacher", "pusher") and "/" in cells[4]:
            committed.setdefault((cells[0], cells[1]), cells[4:8])  # paper, then learner, supervisor, PETS
    rows = re.findall(r"^\| (Reacher|Pusher), (linear|MLP) \| (.+?) \| (.+?) \|$", _readme(), re.M)
    assert len(rows) == 4
    for task, learner, ours, paper in rows:
        quoted = [p.strip() for p in ours.split(" / ")]
        paper_cell, *cells = committed[(task.lower(), learner.lower())]
        want = [re.sub(r" \[.*\]$", "", c) for c in cells]  # mean ± std, without the interval
        assert [q.replace("−", "-") for q in quoted] == want, (task, learner)
        assert paper.replace("−", "-") == paper_cell, (task, learner)


def _committed_table1() -> tuple[dict, dict, dict]:
    """The committed 3-seed table's rows: (task, learner) -> columns, claims, regret cells."""
    with open(os.path.join(RESULTS, "table1_3_seeds", "table1.md"), encoding="utf-8") as f:
        lines = f.read().splitlines()
    columns, claims, regret = {}, {}, {}
    section = None
    for line in lines:
        if line.startswith("### "):
            section = line[4:]
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) < 3 or cells[0] not in ("reacher", "pusher"):
            continue
        key = (cells[0], cells[1])
        if section is None and len(cells) == 8:
            columns[key] = cells[5:8]
        elif section == "Claims" and len(cells) == 4:
            claims[key] = cells[2:4]
        elif section == "Regret growth":
            regret[key] = cells
    return columns, claims, regret


def test_reproducing_page_quotes_the_committed_table():
    """docs/reproducing.md's Table 1 and regret rows are the committed table's numbers."""
    with open(os.path.join(ROOT, "docs", "reproducing.md"), encoding="utf-8") as f:
        page = f.read().replace("−", "-")
    columns, claims, regret = _committed_table1()
    main = re.findall(r"^\| (Reacher|Pusher), (linear|MLP) \| ([^|]+ ± [^|]+) \| (.+?) \| (.+?) \|$", page, re.M)
    assert len(main) == 4
    for task, learner, ours, _, ratio in main:
        key = (task.lower(), learner.lower())
        assert ours.split(" / ") == [re.sub(r" \[.*\]$", "", c) for c in columns[key]], key
        assert ratio.split(" (")[0] == claims[key][0].split(":")[0], key  # learner / PETS [interval]
    growth = re.findall(
        r"^\| (Reacher|Pusher), (linear|MLP) \| [\d. /]+ \| (\w+) \(([^)]+)\) \| ([^|]+) \| ([^|]+) \|$", page, re.M
    )
    assert len(growth) == 4
    for task, learner, verdict, rho, per_seed, floors in growth:
        cells = regret[(task.lower(), learner.lower())]
        assert (f"**{verdict}**", rho, per_seed.strip()) == (cells[3], cells[4], cells[7])
        assert floors.strip() == f"{cells[8]} / {cells[9]}"


def test_links_resolve():
    """Every relative Markdown link and backticked docs/ path in the README and docs/ exists."""
    pages = [README] + [
        os.path.join(ROOT, "docs", p) for p in os.listdir(os.path.join(ROOT, "docs")) if p.endswith(".md")
    ]
    missing = []
    for page in pages:
        with open(page, encoding="utf-8") as f:
            text = f.read()
        base = os.path.dirname(page)
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
            if "://" not in target and not os.path.exists(os.path.join(base, target)):
                missing.append(f"{os.path.relpath(page, ROOT)} -> {target}")
        for target in re.findall(r"`(docs/[\w./-]+\.md)`", text):
            if not os.path.exists(os.path.join(ROOT, target)):
                missing.append(f"{os.path.relpath(page, ROOT)} -> {target}")
    assert not missing, missing


def test_code_points_to_decisions_that_exist():
    """A comment's `docs/decisions.md, "Heading"` names a heading of that page."""
    with open(os.path.join(ROOT, "docs", "decisions.md"), encoding="utf-8") as f:
        headings = {line.lstrip("#").strip() for line in f if line.startswith("#")}
    missing = []
    for top in ("src", "envs", "tests"):
        for folder, _, files in os.walk(os.path.join(ROOT, top)):
            for name in files:
                if name.endswith(".py") and name != "test_readme.py":  # not this test's own pattern
                    with open(os.path.join(folder, name), encoding="utf-8") as f:
                        text = f.read().replace("\n", " ")
                    for heading in re.findall(r'decisions\.md[,;]?\s*(?:#\s*)?"([^"]+)"', text):
                        if heading not in headings:
                            missing.append(f"{name}: {heading}")
    assert not missing, missing
