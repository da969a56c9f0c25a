"""Check a USD file with every validator registered in `pxr.UsdValidation` (the checks behind usdchecker).

The usd-core wheel ships no usdchecker binary; this runs the same validation framework
from Python. Usage: `python -m exporters.validate FILE...` prints each issue and exits 1
if any file has one.
"""

from __future__ import annotations

import os
import sys

from pxr import Tf, Usd, UsdValidation

REPORTED = (UsdValidation.ValidationErrorType.Error, UsdValidation.ValidationErrorType.Warn)


def validator_names() -> list[str]:
    """Names of the validators `validate` runs, sorted."""
    return sorted(v.GetMetadata().name for v in _validators())


def _validators():
    return UsdValidation.ValidationRegistry().GetOrLoadAllValidators()


def validate(path: str | os.PathLike) -> list[str]:
    """Errors and warnings about the stage at `path`, as usdchecker words them
    ("Error: (validator.ErrorName) message"); an empty list means clean.
    """
    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as e:
        reasons = "; ".join(getattr(a, "commentary", str(a)) for a in e.args)
        return [f"Error: cannot open {path}: {reasons}"]
    if stage is None:
        return [f"Error: cannot open {path}"]
    context = UsdValidation.ValidationContext(_validators())
    return sorted(e.GetErrorAsString() for e in context.Validate(stage) if e.GetType() in REPORTED)


def main(argv: list[str] | None = None) -> int:
    paths = sys.argv[1:] if argv is None else argv
    if not paths:
        print("usage: python -m exporters.validate FILE...", file=sys.stderr)
        return 2
    failed = False
    for path in paths:
        issues = validate(path)
        failed |= bool(issues)
        for issue in issues:
            print(f"{path}: {issue}")
        if not issues:
            print(f"{path}: ok")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
