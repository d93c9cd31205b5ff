"""Configuration: the run config and its parser (``config.py``), the config sections every
method shares (``schema.py``), name registries (``registry.py``) and the method registry
(``method_registry.py``)."""
