"""Training: the trainer (``train.py``), the frozen-stack cache (``cache.py``), checkpoint I/O
(``checkpoint.py``, written atomically with a manifest by ``crossllm/files.py``), model cards
(``card.py``), the Hugging Face Hub (``hub.py``) and the comparison command (``compare.py``)."""
