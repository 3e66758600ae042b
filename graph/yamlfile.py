"""Configuration is data: a YAML file (or a built-in one, by name) validated by a pydantic model.

Bodies, colour tables and characters all load through here, so they share one
way of being found and one form of error: `FILE:LINE: key: what is wrong`.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)


def find_builtin_or_file(name_or_path: str | Path, builtin_dir: Path, what: str, error: type[Exception]) -> Path:
    path = Path(name_or_path)
    if path.is_file():
        return path
    builtin = builtin_dir / f"{name_or_path}.yaml"
    if builtin.is_file():
        return builtin
    known = ", ".join(sorted(p.stem for p in builtin_dir.glob("*.yaml")))
    raise error(f"{name_or_path}: no such {what} file or built-in {what} (built-in: {known})")


def load_model(path: Path, model: type[M], error: type[Exception]) -> M:
    """Parse and validate; any defect becomes `error` with the file, line (YAML) or key (schema)."""
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise error(f"{path}:{mark.line + 1 if mark else 0}: YAML syntax error") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read ({exc})") from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        raise error(f"{path}: {where + ': ' if where else ''}{err['msg'].removeprefix('Value error, ')}") from None


def write_atomic(path: Path, text: str) -> None:
    """Whole or not at all: a temporary file beside it, then one rename."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextmanager
def written_beside(out: Path, names: Sequence[str], side: str) -> Iterator[Path]:
    """A folder `side` in `out` to write files `names` into; when the block ends well each is moved over its old
    one in `out` (a reader sees the old file or the new, whole), and the folder goes either way."""
    folder = out / side
    try:
        folder.mkdir(parents=True, exist_ok=True)
        yield folder
        for name in names:
            os.replace(folder / name, out / name)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
