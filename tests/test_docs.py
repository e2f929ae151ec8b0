"""The README and docs/ say what the code does: every command in them parses with the CLI's own parser (never run),
every file, make target, link and anchor they name exists, and the README's headline figures are the rows of
docs/benchmarks.md they link to."""

from __future__ import annotations

import ast
import contextlib
import importlib
import io
import re
import shlex
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BENCHMARKS = ROOT / "docs" / "benchmarks.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
SHELL = {"sh", "bash", "shell", "console", "zsh"}
MAX_HEADLINE_FIGURES = 8
CONTROL = {"&&", "||", ";", "|", "&"}
REDIRECT = re.compile(r"^(\d?>>?|&>|<)(.*)$")
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_]*(\.[a-z]+)?$|<[^>]*>|^\[|^\.\.\.$")
NAMED_FILE = re.compile(r"(?<![\w/.<-])((?:scenarios|sweeps)/[\w./-]+\.toml)")


# --- reading markdown --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Block:
    page: Path
    line: int  # 1-based line of the opening fence
    lang: str
    text: str


def rel(page: Path) -> str:
    return str(page.relative_to(ROOT))


@cache
def blocks(page: Path) -> tuple[Block, ...]:
    found, lang, start, body = [], None, 0, []
    for i, line in enumerate(page.read_text().splitlines(), 1):
        fence = re.match(r"^\s*(```|~~~)\s*([\w+-]*)", line)
        if fence and lang is None:
            lang, start, body = fence.group(2), i, []
        elif fence and lang is not None:
            found.append(Block(page, start, lang, "\n".join(body)))
            lang = None
        elif lang is not None:
            body.append(line)
    assert lang is None, f"{rel(page)}:{start}: code block never closed"
    return tuple(found)


@cache
def prose(page: Path) -> str:
    """The page without code blocks, inline code and HTML comments (line count kept, for messages)."""
    out, fenced = [], False
    for line in page.read_text().splitlines():
        if re.match(r"^\s*(```|~~~)", line):
            fenced = not fenced
            out.append("")
            continue
        out.append("" if fenced else line)
    text = "\n".join(out)
    text = re.sub(r"<!--.*?-->", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.S)
    return re.sub(r"`[^`\n]*`", "``", text)


def github_slug(heading: str) -> str:
    """GitHub's heading anchor: the rendered text, lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = re.sub(r"<[^>]+>", "", text).replace("`", "")
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


@cache
def anchors(page: Path) -> frozenset[str]:
    seen: dict[str, int] = {}
    found = set()
    for line in prose(page).splitlines():
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            slug = github_slug(m.group(1))
            found.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
            seen[slug] = seen.get(slug, 0) + 1
    text = page.read_text()
    found.update(re.findall(r"<a\s+(?:id|name)=\"([^\"]+)\"", text))
    return frozenset(found)


def links(page: Path) -> list[tuple[int, str]]:
    found = []
    for i, line in enumerate(prose(page).splitlines(), 1):
        for m in re.finditer(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)", line):
            found.append((i, m.group(1)))
        for m in re.finditer(r"<(?:a|img)\s[^>]*(?:href|src)=\"([^\"]+)\"", line):
            found.append((i, m.group(1)))
    return found


def table_rows(lines: list[str]) -> list[tuple[int, list[str], list[str]]]:
    """(line index, header cells, row cells) of every table row."""
    rows, header = [], None
    for i, line in enumerate(lines):
        if not line.startswith("|"):
            header = None
            continue
        cells = split_row(line)
        if header is None:
            header = cells
        elif not all(re.fullmatch(r":?-+:?", c) for c in cells):
            rows.append((i, header, cells))
    return rows


def split_row(line: str) -> list[str]:
    cells = re.split(r"(?<!\\)\|", line.strip())[1:-1]
    return [c.strip() for c in cells]


def numbers(text: str) -> list[float]:
    text = re.sub(r"<[^>]+>|`", "", text)
    return [float(n) for n in NUMBER.findall(text)]


# --- the CLI's own parsers ---------------------------------------------------------------------------------------

@cache
def parsers() -> dict:
    """Subcommand -> its argparse parser; `capsules` is app/tools/capsule_fit.py's own."""
    from app.cli import build_parser
    from app.tools.capsule_fit import build_parser as capsules_parser

    top = build_parser()
    (sub,) = [a for a in top._actions if a.__class__.__name__ == "_SubParsersAction"]
    found = dict(sub.choices)
    found["capsules"] = capsules_parser()
    return found


def options_of(name: str) -> set[str]:
    return set(parsers()[name]._option_string_actions)


def robot_exists(name: str) -> bool:
    return (ROOT / "robot_models" / name / "robot.toml").is_file()


def parse_cli(argv: list[str], where: str):
    """`orbit-teleop ARGV` parsed as main() would, without running it; returns (subcommand, namespace)."""
    assert argv, f"{where}: orbit-teleop without a subcommand"
    name = argv[0]
    assert name in parsers(), f"{where}: no subcommand {name!r} (known: {', '.join(sorted(parsers()))})"
    parser = parsers()[name]
    known = options_of(name)
    for token in argv[1:]:
        if token == "--":
            break
        if token.startswith("-") and not NUMBER.fullmatch(token):
            option = token.split("=", 1)[0]
            assert option in known, f"{where}: `{name}` has no option {option} (argparse would take a prefix)"
    if "-h" in argv or "--help" in argv:
        return name, None  # prints the help and exits 0: the options named were checked above
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            ns, unknown = parser.parse_known_args(argv[1:])
    except SystemExit:
        pytest.fail(f"{where}: `orbit-teleop {shlex.join(argv)}` is refused: {err.getvalue().strip()}")
    assert not unknown, f"{where}: `orbit-teleop {shlex.join(argv)}`: unrecognized {unknown}"
    return name, ns


def check_cli(argv: list[str], where: str):
    """Parsed, and what it names exists: scenario files (with their --set keys, loaded, not run) and robots."""
    from app.config.errors import ConfigError
    from app.config.scenario import load_scenario

    name, ns = parse_cli(argv, where)
    if ns is None:
        return name, ns
    for token in argv:
        if token.endswith(".toml"):
            assert (ROOT / token).is_file(), f"{where}: no file {token}"
    scenario = getattr(ns, "scenario", None)
    if scenario:
        try:
            load_scenario(ROOT / scenario, list(getattr(ns, "set", []) or []))
        except ConfigError as e:
            pytest.fail(f"{where}: {scenario} with {ns.set}: {e}")
    robot = getattr(ns, "robot", None)
    if robot is not None:
        assert robot_exists(robot), f"{where}: no robot {robot!r} in robot_models/"
    return name, ns


@cache
def make_targets() -> frozenset[str]:
    targets = set()
    for line in (ROOT / "Makefile").read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_./ -]+?)\s*::?(?!=)", line)
        if m:
            targets.update(t for t in m.group(1).split() if not t.startswith("."))
    return frozenset(targets)


def check_make(argv: list[str], where: str) -> None:
    makefile = (ROOT / "Makefile").read_text()
    for token in argv:
        if token.startswith("-"):
            continue
        if "=" in token:
            var, value = token.split("=", 1)
            assert f"$({var})" in makefile, f"{where}: the Makefile does not use {var}"
            if value.endswith(".toml"):
                assert (ROOT / value).is_file(), f"{where}: no file {value}"
            if var == "ROBOT":
                assert robot_exists(value), f"{where}: no robot {value!r} in robot_models/"
        else:
            assert token in make_targets(), f"{where}: no make target {token!r} (have {sorted(make_targets())})"


def shell_commands(block: Block):
    """Each simple command of a shell block, as (where, argv): comments, redirections and `\\` continuations
    handled; `&&`, `|` and `;` split commands."""
    text = re.sub(r"\\\n", " ", block.text)
    for k, line in enumerate(text.splitlines()):
        line = re.sub(r"^\s*\$\s+", "", line)
        where = f"{rel(block.page)}:{block.line + 1 + k}"
        try:
            tokens = shlex.split(line, comments=True)
        except ValueError as e:
            pytest.fail(f"{where}: not a shell line ({e}): {line}")
        argv, skip = [], False
        for token in [*tokens, ";"]:
            if skip:
                skip = False
            elif token in CONTROL:
                if argv:
                    yield where, argv
                argv = []
            elif REDIRECT.match(token):
                skip = REDIRECT.match(token).group(2) == "" and not token.endswith("&1")
            else:
                argv.append(token)


def cli_argv(argv: list[str]) -> list[str] | None:
    """The arguments after `orbit-teleop` (also `.venv/bin/orbit-teleop`), or None for another program."""
    return argv[1:] if argv and Path(argv[0]).name == "orbit-teleop" else None


def all_blocks(langs: set[str]):
    for page in PAGES:
        for b in blocks(page):
            if b.lang in langs:
                yield b


# --- (b) commands ------------------------------------------------------------------------------------------------

def test_every_code_block_says_its_language():
    unlabelled = [f"{rel(b.page)}:{b.line}" for page in PAGES for b in blocks(page) if not b.lang]
    assert not unlabelled, f"code blocks without a language (sh, text, toml, python ...): {unlabelled}"


def test_every_command_in_shell_blocks_parses_and_names_what_exists():
    checked = {"orbit-teleop": 0, "make": 0}
    for block in all_blocks(SHELL):
        for where, argv in shell_commands(block):
            placeholders = [t for t in argv if PLACEHOLDER.search(t)]
            assert not placeholders, f"{where}: synopsis {placeholders} in a shell block: put it in a text block"
            if (args := cli_argv(argv)) is not None:
                check_cli(args, where)
                checked["orbit-teleop"] += 1
            elif argv[0] == "make":
                check_make(argv[1:], where)
                checked["make"] += 1
            elif "pytest" in argv:
                for token in argv:
                    if token.startswith("tests/"):
                        assert (ROOT / token.split("::")[0]).is_file(), f"{where}: no test file {token}"
    assert checked["orbit-teleop"] >= 20 and checked["make"] >= 3, checked


def test_synopsis_lines_name_only_options_their_subcommand_has():
    synopses = 0
    for block in all_blocks({"text"}):
        for k, line in enumerate(block.text.splitlines()):
            where = f"{rel(block.page)}:{block.line + 1 + k}"
            synopses += check_synopsis(line, where)
    assert synopses >= 8, synopses


def check_synopsis(line: str, where: str) -> bool:
    """A synopsis (`[optional]`, `...`, placeholders) checked option by option against its subcommand's parser."""
    words = line.split()
    if not words or Path(words[0]).name != "orbit-teleop":
        return False  # also `orbit-teleop: error: ...`, a message
    assert len(words) > 1 and words[1] in parsers(), f"{where}: no subcommand in {line!r}"
    options = re.findall(r"(?<![\w-])(--?[A-Za-z][\w-]*)", " ".join(words[2:]))
    missing = [o for o in options if o not in options_of(words[1])]
    assert not missing, f"{where}: `{words[1]}` has no option {missing}"
    for named in NAMED_FILE.findall(line):
        assert (ROOT / named).is_file(), f"{where}: no file {named}"
    return True


def test_make_targets_and_scenario_files_named_in_prose_exist():
    for page in PAGES:
        text = page.read_text()
        for named in NAMED_FILE.findall(text):
            assert (ROOT / named).is_file(), f"{rel(page)}: no file {named}"
        for m in re.finditer(r"`make ([^`]+)`", text):
            check_make(shlex.split(m.group(1)), f"{rel(page)}: `make {m.group(1)}`")
        for m in re.finditer(r"`((?:\.venv/bin/)?orbit-teleop [^`]+)`", prose_with_code(page)):
            check_synopsis(m.group(1), f"{rel(page)}: `{m.group(1)}`")


def prose_with_code(page: Path) -> str:
    """The page without its code blocks (inline code kept)."""
    kept, fenced = [], False
    for line in page.read_text().splitlines():
        if re.match(r"^\s*(```|~~~)", line):
            fenced = not fenced
        elif not fenced:
            kept.append(line)
    return "\n".join(kept)


def test_python_blocks_compile_and_import_what_exists():
    for block in all_blocks({"python"}):
        where = f"{rel(block.page)}:{block.line}"
        tree = ast.parse(block.text, filename=where)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("app"):
                module = importlib.import_module(node.module)
                for alias in node.names:
                    if not hasattr(module, alias.name):
                        importlib.import_module(f"{node.module}.{alias.name}")
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "cmd":
                from app.server import commands

                assert hasattr(commands, node.attr), f"{where}: app.server.commands has no {node.attr}"


def test_scenario_examples_are_valid_scenarios():
    from app.config.scenario import parse_scenario

    examples = [b for b in all_blocks({"toml"}) if "mode" in tomllib.loads(b.text)]
    assert examples
    for block in examples:
        parse_scenario(tomllib.loads(block.text), source=f"{rel(block.page)}:{block.line}")


# --- (c) links ---------------------------------------------------------------------------------------------------

def test_every_relative_link_image_and_anchor_resolves():
    checked = 0
    for page in PAGES:
        for line, target in links(page):
            where = f"{rel(page)}:{line}: {target}"
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):
                continue  # http:, https:, mailto:
            path, _, fragment = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            assert dest.is_relative_to(ROOT), f"{where}: outside the repository"
            assert dest.exists(), f"{where}: no such file"
            if fragment:
                assert dest.suffix == ".md", f"{where}: an anchor into a file that is not markdown"
                assert fragment in anchors(dest), f"{where}: no anchor #{fragment} in {rel(dest)}"
            checked += 1
    assert checked >= 50, checked


def test_github_slugs():
    assert github_slug("The paper's test, exported") == "the-papers-test-exported"
    assert github_slug("Sessions: recording, replay, export") == "sessions-recording-replay-export"
    assert github_slug("`run` and `--set`") == "run-and---set"
    assert github_slug("The [browser](ui.md) app") == "the-browser-app"


def test_the_readme_stays_short_and_shows_the_screenshot():
    text = README.read_text()
    assert len(text.splitlines()) <= 200
    assert "](static/screenshot.png)" in text
    assert "make run" in text and "make test" in text


# --- (a) the headline figures ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BenchRow:
    header: list[str]
    cells: list[str]
    section: str  # the text from the heading above the row to the next heading


@cache
def bench_rows() -> dict[str, BenchRow]:
    lines = BENCHMARKS.read_text().splitlines()
    heads = [i for i, line in enumerate(lines) if re.match(r"^#{1,6}\s", line)] + [len(lines)]
    rows: dict[str, BenchRow] = {}
    for i, header, cells in table_rows(lines):
        for anchor in re.findall(r"<a\s+(?:id|name)=\"([^\"]+)\"", lines[i]):
            assert anchor not in rows, f"docs/benchmarks.md: anchor #{anchor} twice"
            start = max(h for h in heads if h <= i)
            end = min(h for h in heads if h > i)
            rows[anchor] = BenchRow(header, cells, "\n".join(lines[start:end]))
    return rows


def section_commands(section: str) -> list[list[str]]:
    found = []
    for block in re.findall(r"```(?:sh|bash|shell)\n(.*?)```", section, flags=re.S):
        for _, argv in shell_commands(Block(BENCHMARKS, 0, "sh", block)):
            if (args := cli_argv(argv)) is not None:
                found.append(args)
    found += [shlex.split(c)[1:] for c in re.findall(r"`(orbit-teleop [^`]+)`", section)]
    return found


def headline_rows() -> list[list[str]]:
    lines = README.read_text().splitlines()
    start = lines.index("## Headline figures")
    end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("## "))
    return [cells for _, _, cells in table_rows(lines[start:end])]


def same_run(a, b) -> bool:
    """Two parsed commands that measure the same thing: output paths and formats aside."""
    ignore = {"out", "json", "quiet", "record", "func"}

    def kept(ns):
        return {k: v for k, v in vars(ns).items() if k not in ignore}

    return kept(a) == kept(b)


def test_every_benchmark_row_names_its_machine_and_command():
    machines = {a for a in bench_rows() if a.startswith("machine-")}
    assert machines
    for anchor, row in bench_rows().items():
        if anchor in machines:
            continue
        named = set(re.findall(r"\(#(machine-[\w-]+)\)", row.section))
        assert named and named <= machines, f"docs/benchmarks.md#{anchor}: its section names no machine"
        has_command = section_commands(row.section) or "pytest" in row.section
        assert has_command, f"docs/benchmarks.md#{anchor}: its section gives no command"


def test_readme_figures_are_rows_of_benchmarks_with_the_same_values_and_command():
    rows = headline_rows()
    assert 1 <= len(rows) <= MAX_HEADLINE_FIGURES, f"{len(rows)} headline figures (at most {MAX_HEADLINE_FIGURES})"
    for cells in rows:
        line = " | ".join(cells)
        found = re.findall(r"\[([^\]]+)\]\(docs/benchmarks\.md#([\w-]+) \"([^\"]+)\"\)", line)
        assert len(found) == 1, f"README figure {cells[0]!r}: one link [value](docs/benchmarks.md#row \"column\")"
        value, anchor, column = found[0]
        assert anchor in bench_rows(), f"README figure {cells[0]!r}: no row #{anchor} in docs/benchmarks.md"
        row = bench_rows()[anchor]
        assert column in row.header, f"#{anchor}: no column {column!r} in {row.header}"
        there = row.cells[row.header.index(column)]
        assert numbers(value) and numbers(value) == numbers(there), \
            f"README {cells[0]!r}: {value!r}, docs/benchmarks.md#{anchor} {column!r}: {there!r}"
        commands = re.findall(r"`((?:\.venv/bin/)?orbit-teleop [^`]+)`", cells[-1])
        assert len(commands) == 1, f"README figure {cells[0]!r}: one `orbit-teleop ...` command to reproduce it"
        where = f"README.md, {cells[0]!r}"
        name, ns = check_cli(shlex.split(commands[0])[1:], where)
        measured = [parse_cli(c, f"docs/benchmarks.md#{anchor}") for c in section_commands(row.section)]
        assert any(n == name and same_run(ns, m) for n, m in measured), \
            f"{where}: `{commands[0]}` is not the command docs/benchmarks.md#{anchor} was measured with"


def test_the_figure_check_catches_a_wrong_value():
    assert numbers("3.26e-02 (from 0.60)") == [0.0326, 0.6]
    assert numbers("0.99-1.01") == [0.99, 1.01]
    assert numbers("-37, 184, -9") == [-37.0, 184.0, -9.0]
    assert numbers("0.256 ms") != numbers("0.256 / 0.441")
