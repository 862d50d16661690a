"""The user documentation (docs/) cannot drift from the code: every mission key the loader accepts
is on the mission page, every command-line option on the CLI page, every link resolves, nothing
points outside the repository, the example missions plan and fly, and the gain-table reader in
another language gives lpmav's own commands."""
from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from lpmav import cli, mission

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def _page(name: str) -> str:
    return (DOCS / name).read_text(encoding="utf-8")


def _mission_keys() -> list[str]:
    """Every key path the loader accepts: its ``_<SECTION>_KEYS`` tables (``_TOP_KEYS`` at the
    top level), read from the module so that a key added there is a key to document."""
    keys = []
    for name, value in vars(mission).items():
        found = re.fullmatch(r"_([A-Z]+)_KEYS", name)
        if found and isinstance(value, tuple):
            section = found.group(1).lower()
            keys += [k if section == "top" else f"{section}.{k}" for k in value]
    return keys


def test_the_loader_key_tables_are_found():
    keys = _mission_keys()
    assert {"lpmav", "map.boundary", "vehicle.max_speed", "objective.goal"} <= set(keys)


@pytest.mark.parametrize("key", _mission_keys())
def test_every_mission_key_is_documented(key):
    """Each accepted key appears as `key` (in backticks) on the mission page."""
    assert f"`{key}`" in _page("mission.md"), f"docs/mission.md does not document `{key}`"


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _options(parser: argparse.ArgumentParser) -> list[str]:
    return [opt for action in parser._actions for opt in action.option_strings
            if opt not in ("-h", "--help")]


def _section(text: str, heading: str) -> str:
    """The text of one ``## heading`` section of a page."""
    start = text.index(f"\n## {heading}\n")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def _cli_cases() -> list[tuple[str, str]]:
    top = cli._parser()
    cases = [("Options of every command", opt) for opt in _options(top)]
    for name, sub in _subparsers(top).items():
        cases += [(f"lpmav {name}", opt) for opt in _options(sub)]
    from sitl_mock.__main__ import build_parser
    cases += [("python -m sitl_mock", opt) for opt in _options(build_parser())]
    return cases


def test_every_command_has_a_section():
    text = _page("cli.md")
    for name in _subparsers(cli._parser()):
        assert f"\n## lpmav {name}\n" in text, f"docs/cli.md has no section for lpmav {name}"


@pytest.mark.parametrize("section, option", _cli_cases())
def test_every_command_line_option_is_documented(section, option):
    """Each option of each parser appears, in backticks, in its command's section."""
    body = _section(_page("cli.md"), section)
    assert re.search(rf"`{re.escape(option)}[` \[=]", body), \
        f"docs/cli.md, section {section!r}, does not document {option}"


def _user_files() -> list[Path]:
    files = [ROOT / "README.md", ROOT / "pyproject.toml", *DOCS.glob("*.md")]
    for folder in ("lpmav", "sitl_mock", "missions", "tools"):
        files += [p for p in (ROOT / folder).rglob("*") if p.is_file() and p.suffix in
                  (".py", ".yaml", ".md", ".json", ".txt")]
    return files


def _without_test_config(path: Path, text: str) -> str:
    """pyproject.toml without its pytest section: test configuration, like tests/, may name
    the folder of real autopilots that the SITL tests use when it exists."""
    if path.name != "pyproject.toml":
        return text
    return re.sub(r"\[tool\.pytest\.ini_options\].*?(?=^\[)", "", text,
                  flags=re.DOTALL | re.MULTILINE)


def test_nothing_a_user_gets_points_outside_the_repository():
    for path in _user_files():
        text = _without_test_config(path, path.read_text(encoding="utf-8", errors="replace"))
        for bad in ("../shared", "/work/shared", "/work/"):
            assert bad not in text, f"{path.relative_to(ROOT)} mentions {bad}"


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    return {_slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", path.read_text(encoding="utf-8"),
                                                   re.MULTILINE)}


@pytest.mark.parametrize("page", [ROOT / "README.md", *sorted(DOCS.glob("*.md"))],
                         ids=lambda p: p.name)
def test_every_link_resolves(page):
    """Relative links name existing files, and their #anchors existing headings."""
    text = page.read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+://", target):
            continue
        file, _, anchor = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        assert dest.exists(), f"{page.name}: link to missing {target}"
        if anchor and dest.suffix == ".md":
            assert anchor in _anchors(dest), f"{page.name}: no heading for #{anchor} in {dest.name}"


def _examples() -> dict[str, str]:
    """The YAML blocks of docs/ whose first line is ``# file: NAME.yaml``, by file name."""
    out = {}
    for page in sorted(DOCS.glob("*.md")):
        text = page.read_text(encoding="utf-8")
        for indent, block in re.findall(r"^( *)```yaml\n(.*?)^ *```", text, re.DOTALL | re.MULTILINE):
            block = textwrap.dedent(block) if indent else block
            first = block.splitlines()[0]
            if first.startswith("# file: "):
                out[first[len("# file: "):].strip()] = block
    return out


def test_the_mission_page_has_the_examples_it_promises():
    assert {"room.yaml", "loop.yaml", "corridor.yaml", "corridor.world.yaml"} <= set(_examples())


@pytest.mark.parametrize("name", sorted(k for k in _examples() if ".world." not in k))
def test_example_missions_plan_and_fly(name, tmp_path, capsys):
    """Each example mission plans (exit 0, no cell without progress) and every simulated start
    succeeds; each example world flies its mission's gains."""
    examples = _examples()
    path = tmp_path / name
    path.write_text(examples[name], encoding="utf-8")
    table = tmp_path / name.replace(".yaml", ".gains.json")
    assert cli.main(["plan", str(path), "-o", str(table), "-q"]) == 0
    assert "S_l = 0" not in capsys.readouterr().err
    assert cli.main(["sim", str(table), "--starts", "24", "-q"]) == 0
    for world in [k for k in examples if k.startswith(name[:-len(".yaml")] + ".world.")]:
        (tmp_path / world).write_text(examples[world], encoding="utf-8")
        assert cli.main(["sim", str(table), "--world", str(tmp_path / world), "--starts", "24",
                         "-q"]) == 0, world


def _js_reader() -> str:
    blocks = re.findall(r"```js\n(.*?)```", _page("gains.md"), re.DOTALL)
    return next(b for b in blocks if "module.exports" in b)


@pytest.mark.skipif(shutil.which("node") is None, reason="needs Node.js to run the JS reader")
@pytest.mark.parametrize("mission_name", ["building", "patrol", "office"])
def test_the_javascript_reader_gives_lpmavs_commands(mission_name, tmp_path):
    """docs/gains.md's reader, run by Node.js on a shipped table at a point well inside every
    cell, gives the cell and the command lpmav's Controller gives."""
    from lpmav import gains
    from lpmav.plan import planner as plan
    from lpmav.onboard.control import Controller
    from lpmav.polygon import centroid

    table = plan.plan(mission.load(ROOT / "missions" / f"{mission_name}.yaml")).table
    path = tmp_path / "t.gains.json"
    gains.save(table, path)
    velocity = (0.1, -0.2) if table.order == 2 else None
    cases = []
    for c in table.cells:
        p = centroid(c.vertices)
        fixes = {i: (q[0] - p[0], q[1] - p[1]) for i, q in enumerate(table.landmarks)}
        cmd = Controller(table, 0.05).step(fixes, velocity)
        cases.append({"fixes": {str(k): v for k, v in fixes.items()}, "cell": cmd.cell,
                      "velocity": cmd.velocity, "accel": cmd.accel})
    (tmp_path / "lpmav_gains.js").write_text(_js_reader(), encoding="utf-8")
    (tmp_path / "cases.json").write_text(json.dumps(cases), encoding="utf-8")
    driver = """
const { loadGains, step } = require("./lpmav_gains.js");
const t = loadGains(process.argv[2]);
const cases = JSON.parse(require("fs").readFileSync("cases.json", "utf8"));
const v = process.argv[3] === "null" ? null : JSON.parse(process.argv[3]);
console.log(JSON.stringify(cases.map((k) => step(t, new Map(Object.entries(k.fixes).map(
  ([id, f]) => [Number(id), f])), v, 0.05))));
"""
    (tmp_path / "driver.js").write_text(driver, encoding="utf-8")
    out = subprocess.run(["node", "driver.js", str(path), json.dumps(velocity)], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60, check=True)
    got = json.loads(out.stdout)
    for case, js in zip(cases, got):
        assert js is not None and js["cell"] == case["cell"]
        assert js["velocity"] == pytest.approx(list(case["velocity"]), abs=1e-12)
        if case["accel"] is not None:
            assert js["accel"] == pytest.approx(list(case["accel"]), abs=1e-12)


def test_the_log_page_reader_runs(tmp_path):
    """The plain-mcap reading example of docs/log.md works on a real log."""
    table = tmp_path / "b.gains.json"
    assert cli.main(["plan", str(ROOT / "missions" / "building.yaml"), "-o", str(table), "-q"]) == 0
    log = tmp_path / "lpmav-20260101-120000.mcap"
    assert cli.main(["sim", str(table), "--starts", "2", "-q", "--log", str(log)]) == 0
    code = re.findall(r"```python\n(.*?)```", _page("log.md"), re.DOTALL)[-1]
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=60, check=False)
    assert out.returncode == 0, out.stderr
    assert len(out.stdout.splitlines()) > 10


def _command_lines() -> list[tuple[str, str]]:
    """(page, line) for every ``lpmav ...`` or ``python -m sitl_mock ...`` command in a shell
    block of docs/ or the README, continuation lines joined."""
    out = []
    for page in [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]:
        text = page.read_text(encoding="utf-8")
        for block in re.findall(r"```(?:sh|bash)\n(.*?)```", text, re.DOTALL):
            for line in block.replace("\\\n", " ").splitlines():
                line = re.sub(r'"?\$\([^)]*\)"?', "FILE", line)  # a shell substitution
                line = line.split(" #")[0].split(" | ")[0].strip()
                if line.startswith(("lpmav ", "python -m sitl_mock ")):
                    out.append((page.name, line))
    return out


def test_the_documented_commands_use_only_real_options():
    """Every option in a documented command line is an option of that command."""
    from sitl_mock.__main__ import build_parser
    subs = _subparsers(cli._parser())
    for page, line in _command_lines():
        words = line.split()
        if words[0] == "python":
            parser, rest = build_parser(), words[3:]
        else:
            assert words[1] in subs or words[1].startswith("-"), (page, line)
            parser, rest = (subs[words[1]], words[2:]) if words[1] in subs else \
                (cli._parser(), words[1:])
        known = set(_options(parser)) | {"-h", "--help"}
        for word in rest:
            if word.startswith("-") and not re.fullmatch(r"-[\d.,-]+", word):
                assert word.split("=")[0] in known, f"{page}: {line!r}: no option {word}"
    assert len(_command_lines()) > 30
