"""Every code block of the README, and every example of `probrul <command> --help`, still works:
each `probrul ...` command line parses with the real argparse parser, each `python -c` snippet
compiles, and the python blocks run (the prior-swap block calibrates 12 snapshots of real data)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

import probrul.cli as cli

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCK = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
ENV = re.compile(r"^[A-Z_][A-Z0-9_]*=")


def blocks(language: str) -> list[str]:
    return [body for lang, body in BLOCK.findall(README.read_text(encoding="utf-8")) if lang == language]


SEPARATORS = {"&&", "||", ";", "|", "do", "done", "then"}


def command_lines(text: str, *, prose: bool = False) -> list[list[str]]:
    """The argument lists of every ``probrul`` command in shell text: continuation lines joined,
    comments dropped, ``&&`` / ``;`` chains and ``for ...; do ...; done`` split, ``VAR=value``
    prefixes dropped, and usage brackets (``[PATH] [--json]``) read as if the parts were given.
    ``prose``: the text mixes commands with sentences (a --help epilog); only lines that start
    with ``probrul`` (after ``VAR=value`` prefixes) are read."""
    text = re.sub(r"\\\n", " ", text)
    found = []
    for line in text.splitlines():
        if prose and not re.match(r"^\s*([A-Z_][A-Z0-9_]*=\S+\s+)*probrul\s", line):
            continue
        tokens: list[str] = []
        for token in shlex.split(line.replace("[", "").replace("]", ""), comments=True):
            tokens += [token[:-1], ";"] if token.endswith(";") and token != ";" else [token]
        segment: list[str] = []
        for token in [*tokens, ";"]:
            if token not in SEPARATORS:
                segment.append(token)
                continue
            while segment and ENV.match(segment[0]):
                segment.pop(0)
            if segment[:1] == ["probrul"]:
                found.append(segment[1:])
            segment = []
    return found


def python_c_snippets(text: str) -> list[str]:
    text = re.sub(r"\\\n", " ", text)
    snippets = []
    for line in text.splitlines():
        tokens = shlex.split(line, comments=True)
        snippets += [tokens[i + 1] for i, t in enumerate(tokens[:-1]) if t == "-c" and i and "python" in tokens[i - 1]]
    return snippets


README_COMMANDS = [argv for body in blocks("bash") for argv in command_lines(body)]
EPILOG_COMMANDS = [
    argv for name, text in vars(cli).items() if name.startswith("EPILOG_") for argv in command_lines(text, prose=True)
]


def _parses(argv: list[str]) -> None:
    parser = cli.build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help exits 0; a bad line exits 2 with the reason on stderr
        assert exc.code == 0, f"`probrul {shlex.join(argv)}` does not parse"
        return
    assert getattr(args, "handler", None) is not None or argv in ([], ["--help"]), argv


def test_the_readme_has_commands_to_check():
    assert len(README_COMMANDS) >= 10 and len(EPILOG_COMMANDS) >= 10
    assert ["data", "info"] in README_COMMANDS and ["phm2012"] in README_COMMANDS


@pytest.mark.parametrize("argv", README_COMMANDS, ids=lambda argv: " ".join(argv)[:60])
def test_readme_command_parses(argv, capsys):
    _parses(argv)


@pytest.mark.parametrize("argv", EPILOG_COMMANDS, ids=lambda argv: " ".join(argv)[:60])
def test_help_example_parses(argv, capsys):
    _parses(argv)


@pytest.mark.parametrize("snippet", [s for body in blocks("bash") for s in python_c_snippets(body)])
def test_readme_python_c_snippet_compiles(snippet):
    compile(snippet, "<README python -c>", "exec")


def test_readme_python_blocks_compile():
    bodies = blocks("python")
    assert bodies, "the README lost its python blocks"
    for body in bodies:
        compile(body, "<README python block>", "exec")


@pytest.mark.slow
@pytest.mark.needs_data
def test_readme_python_blocks_run(data_root, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PROBRUL_DATA", str(data_root))
    for body in blocks("python"):
        namespace: dict = {}
        exec(compile(body, "<README python block>", "exec"), namespace)  # noqa: S102 - our own README
    assert "record" in namespace  # the prior-swap block defines what it uses
