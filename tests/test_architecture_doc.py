"""docs/architecture.md against the tree, as ``test_layers.py`` checks ``pyproject.toml``.

- "Where things live": every module (and shipped config) of the project's packages has a row,
  or is named in the row of a folder holding it; every row and every file a row names exists.
- "The report folder": the files listed are those the code writes: what ``peac eval`` owns
  (``peac.report.names.EVAL_OWNED`` and the run's sweep it copies), and the follow stage's files.

Each failure says which module or report file is missing from the doc or is extra in it.
"""

from __future__ import annotations

import re
from pathlib import Path

from peac.experiment import evaluation
from peac.follow.runner import FOLLOW_MD
from peac.report import names
from peac.report.closed_loop_report import FOLLOW_CSV, FOLLOW_SUBDIR, TRAJ_DIR
from tests.test_layers import FOLDERS, ROOT

DOC = ROOT / "docs" / "architecture.md"
#: what a row of a folder must name besides its modules: the configs the package ships
DATA_SUFFIXES = (".toml", ".config")
#: a file named in a row: a path ending in one of the suffixes, not part of a longer word
_NAMED = re.compile(r"(?<![\w./*-])((?:[\w-]+/)*[\w-]+\.(?:py|toml|config))(?![\w])")


def table(heading: str) -> list[list[str]]:
    """The rows (cells, stripped) of the first table under ``## heading``."""
    text = DOC.read_text(encoding="utf-8")
    match = re.search(rf"^## {re.escape(heading)}\n(.*?)(?=^## |\Z)", text, flags=re.M | re.S)
    assert match, f"docs/architecture.md has no section '## {heading}'"
    rows = [line for line in match.group(1).splitlines() if line.startswith("|")]
    cells = [[c.strip() for c in row.strip().strip("|").split("|")] for row in rows]
    return [c for c in cells[2:]]  # past the header and its --- line


def code_name(cell: str) -> str:
    return cell.strip().strip("`")


def tree_files() -> list[str]:
    """Every module of the project's packages (``__init__.py`` aside) and every config they ship."""
    files = []
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts and path.name != "__init__.py" \
                    and (path.suffix == ".py" or path.suffix in DATA_SUFFIXES):
                files.append(path.relative_to(ROOT).as_posix())
    return files


def _names(text: str, path: str) -> bool:
    return re.search(rf"(?<![\w.-]){re.escape(path)}(?![\w])", text) is not None


def test_every_module_has_its_row_and_every_row_exists():
    rows = {code_name(cells[0]): cells[1] for cells in table("Where things live")}
    folders = sorted((p for p in rows if p.endswith("/")), key=len, reverse=True)
    missing, extra = [], []
    for file in tree_files():
        if file in rows:
            continue
        folder = next((f for f in folders if file.startswith(f)), None)
        if folder is None:
            missing.append(f"{file} (no row of its own, none of a folder holding it)")
        elif not _names(rows[folder], file[len(folder):]):
            missing.append(f"{file} (the row of {folder} does not name {file[len(folder):]})")
    for path, text in rows.items():
        if not (ROOT / path).exists():
            extra.append(f"{path} (a row, but no such file or folder)")
            continue
        if path.endswith("/"):
            for named in _NAMED.findall(text):
                if not ((ROOT / path / named).is_file() or (ROOT / named).is_file()):
                    extra.append(f"{path}{named} (named in the row of {path}, but not in the tree)")
    assert not missing and not extra, (
        "docs/architecture.md, 'Where things live', differs from the tree:\n"
        + "".join(f"  missing: {m}\n" for m in missing) + "".join(f"  extra: {e}\n" for e in extra))


def report_files() -> set[str]:
    """The report folder's files (names and glob patterns), from the code that writes them."""
    files = set(names.EVAL_OWNED)              # peac eval (it replaces and removes exactly these)
    files |= set(evaluation._SWEEP_OWNED)      # the run's sweep, which eval copies into the report
    files |= {f"{FOLLOW_SUBDIR}/{FOLLOW_CSV}", f"{FOLLOW_SUBDIR}/{FOLLOW_MD}", f"{FOLLOW_SUBDIR}/{TRAJ_DIR}/"}  # the follow stage
    return files


def test_the_report_file_table_lists_what_the_code_writes():
    listed = [code_name(cells[0]) for cells in table("The report folder")]
    written = report_files()
    missing = sorted(written - set(listed))
    extra = sorted(set(listed) - written)
    twice = sorted({f for f in listed if listed.count(f) > 1})
    assert not missing and not extra and not twice, (
        "docs/architecture.md, 'The report folder', differs from the files the code writes:\n"
        + "".join(f"  missing: {m}\n" for m in missing) + "".join(f"  extra: {e}\n" for e in extra)
        + "".join(f"  listed twice: {t}\n" for t in twice))


def test_every_file_name_of_the_report_is_in_the_code_derived_list():
    """A file-name constant of ``peac.report.names`` that no writer list holds would escape the table."""
    written = " ".join(report_files())
    constants = {k: v for k, v in vars(names).items()
                 if k.isupper() and isinstance(v, str) and not k.endswith("_DIR")}
    unlisted = sorted(f"{k} = {v!r}" for k, v in constants.items() if not _names(written, v))
    assert not unlisted, f"peac.report.names holds report files no writer list names: {unlisted}"
