"""Put the editable install's finder ahead of the path search in this environment.

With `pip install -e .`, `import csched` is resolved by a finder that setuptools appends after
Python's own path search; run from the parent of a checkout that sits in a folder named
`csched`, the search finds that folder first and imports it as an empty namespace package
(`module 'csched' has no attribute 'CONTROLLERS'`). A `.pth` line run at start-up (after
setuptools' own, as `.pth` files run in name order) moves the finder to the front.
"""

from __future__ import annotations

import site
from pathlib import Path

PTH_NAME = "csched-import-first.pth"
LINE = (
    "import sys; sys.meta_path.sort(key=lambda finder: "
    "not getattr(finder, '__module__', '').startswith('__editable___csched_'))\n"
)


def main() -> None:
    target = Path(site.getsitepackages()[0]) / PTH_NAME
    target.write_text(LINE)
    print(f"wrote {target}")


if __name__ == "__main__":
    main()
