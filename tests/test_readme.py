"""The README's `swarm` commands are the CLI's: each one parses with the real parser and passes
the checks the command makes before it starts anything (scenario, overrides, fault rules, chaos
actions); the one the README shows failing fails with the error line it shows."""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path

import pytest

from swarm import config
from swarm.cli import parse_args
from swarm.config.scenario import ConfigError
from swarm.faults.injector import parse_rules

README = Path(__file__).resolve().parents[1] / "README.md"
_PROMPT = re.compile(r"^\s*(?:[\w-]+\$|\$)?\s*((?:[A-Z_]+=\S+\s+)*)(swarm\s.*)$")
_PLACEHOLDER = re.compile(r"[\[\]|…]|\.\.\.|\b[A-Z][A-Z_]*\b")  # `swarm up [SCENARIO] ...`
MIN_INLINE_TOKENS = 4  # an inline `swarm up paper --followers 10`, not a mention of `swarm sim`


def _without_comment(line: str) -> str:
    return shlex.join(shlex.split(line, comments=True))


def readme_commands() -> list[tuple[str, str | None]]:
    """(command, the error line the README shows for it or None): every `swarm` line of the
    code blocks, then every complete inline command of the text."""
    text = README.read_text()
    found: list[tuple[str, str | None]] = []
    for block in re.findall(r"```[a-z]*\n(.*?)```", text, re.S):
        lines = block.replace("\\\n", " ").splitlines()
        for i, line in enumerate(lines):
            m = _PROMPT.match(line)
            if m:
                after = lines[i + 1] if i + 1 < len(lines) else ""
                shown = after.removeprefix("swarm: error: ") if after.startswith("swarm:") else None
                found.append((_without_comment(m.group(2)), shown))
    for span in re.findall(r"`(swarm [^`]+)`", text):
        span = " ".join(span.split())
        if not _PLACEHOLDER.search(span) and len(span.split()) >= MIN_INLINE_TOKENS:
            found.append((span, None))
    return found


def preflight(argv: list[str]) -> None:
    """Parse ``swarm ARGV`` and run the checks its command makes before starting anything."""
    args = parse_args(argv)
    if args.command == "up":
        from swarm.processes.launcher import Launcher

        launcher = Launcher(args)  # scenario, overrides, --fault, --chaos
        shutil.rmtree(launcher.log_dir, ignore_errors=True)
        return
    if hasattr(args, "scenario"):
        config.load(args.scenario, getattr(args, "overrides", []))
    parse_rules(list(getattr(args, "faults", None) or []))


COMMANDS = readme_commands()


def test_the_readme_has_commands_to_check():
    # The extraction itself can break (a new prompt style): 15 is the floor, today 19.
    assert len(COMMANDS) >= 15, COMMANDS
    assert ("swarm up paper", None) in COMMANDS


@pytest.mark.parametrize(("command", "shown_error"), COMMANDS, ids=[c for c, _ in COMMANDS])
def test_a_readme_command_is_valid(command, shown_error):
    argv = shlex.split(command)[1:]
    if shown_error is None:
        try:
            preflight(argv)
        except SystemExit as exc:  # argparse: the message is on stderr
            pytest.fail(f"the README's `{command}` does not parse (exit {exc.code})")
        except ConfigError as exc:
            pytest.fail(f"the README's `{command}` is refused: {exc}")
    else:
        with pytest.raises(ConfigError) as err:
            preflight(argv)
        assert str(err.value) == shown_error
