"""argparse as a user would want it: the nearest spelling suggested, every default shown."""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from typing import Any, NoReturn

__all__ = ["Help", "Parser", "suggestion"]

_CHOICE = re.compile(r"invalid choice: '([^']*)' \(choose from (.*)\)")


def suggestion(word: str, candidates: list[str]) -> str:
    """`` (did you mean X?)`` with the nearest candidate, or nothing when none is near."""
    near = difflib.get_close_matches(word, candidates, n=1, cutoff=0.6)
    return f" (did you mean {near[0]}?)" if near else ""


def _options(parser: argparse.ArgumentParser) -> list[str]:
    return [s for a in parser._actions for s in a.option_strings if s.startswith("--")]


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors suggest the nearest subcommand, choice or flag."""

    def error(self, message: str) -> NoReturn:
        m = _CHOICE.search(message)
        if m:
            message += suggestion(m.group(1), re.findall(r"'([^']*)'", m.group(2)))
        elif message.startswith("unrecognized arguments:"):
            flags = [w for w in message.split(":", 1)[1].split() if w.startswith("-")]
            for flag in flags:
                message += suggestion(flag.split("=", 1)[0], _options(self))
        super().error(message)

    def parse_args(self, args: Any = None, namespace: Any = None) -> Any:
        """As argparse's, but an unknown flag is reported by the subcommand it was given
        to, with the nearest of that subcommand's own flags."""
        words = list(sys.argv[1:] if args is None else args)
        ns, extra = self.parse_known_args(words, namespace)
        if extra:
            sub = self._chosen(words)
            (sub or self).error(f"unrecognized arguments: {' '.join(extra)}")
        return ns

    def _chosen(self, words: list[str]) -> Parser | None:
        """The subcommand's parser: the first word that names one (a subcommand's own
        flags may share the namespace's names, so the namespace cannot say)."""
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                for w in words:
                    chosen = action.choices.get(w)
                    if isinstance(chosen, Parser):
                        return chosen
        return None


class Help(argparse.HelpFormatter):
    """Each flag's help ends with its default, unless it says it already."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        shown = "default" in text.lower() or "%(default)" in text
        quiet = default in (None, argparse.SUPPRESS, False) or not action.option_strings
        if shown or quiet or action.nargs == 0:
            return text
        return f"{text} (default: %(default)s)"
