"""``python -m uvbrdf.cli``: the same as the ``uvbrdf`` command."""

import sys

from uvbrdf.cli.main import main

sys.exit(main())
