"""``python -m limb ...``: the ``limb`` command (:func:`limb.cli.main`), for environments
where the console script is not on ``PATH``."""

import sys

from limb.cli import main

if __name__ == "__main__":
    sys.exit(main())
