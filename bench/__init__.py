"""Micro-benchmarks of deltacl (``python -m bench``); see ``bench/__main__.py``."""
