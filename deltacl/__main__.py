"""``python -m deltacl +scenario=days`` (see :mod:`deltacl.app`)."""

from deltacl.app import main

main()
