"""Training: the trainer (``train.py``), the frozen-stack cache (``cache.py``), checkpoint I/O
(``checkpoint.py``), model cards and the Hugging Face Hub (``hub.py``) and the comparison
command (``compare.py``)."""
