"""``python -m deltacl.reliability [--quick]``: the README's reliability table.

The harness is :mod:`deltacl.testing` (QA, not product); this entry point only runs it.
"""

import sys

from deltacl.testing.__main__ import main

if __name__ == "__main__":
    sys.exit(main())
