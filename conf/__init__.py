"""deltacl's Hydra configs (``deltacl.conf`` when installed).

Importing it registers ``hydra/sweeper=deltacl``, which ``config.yaml`` selects, for a compose
through ``initialize_config_module("deltacl.conf")`` (:mod:`hydra_plugins.deltacl_sweeper`).
"""

import hydra_plugins.deltacl_sweeper  # noqa: F401
