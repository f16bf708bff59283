"""deltacl: continual learning for long-term prosthesis myocontrol from HD-sEMG."""

__version__ = "0.1.0"
