"""The model: :class:`~crossllm.model.modeling.CrossModel` (``modeling.py``), the crossmodal
transformer (``cmt.py``), tokenisation (``text.py``), the lower stack's reused states
(``lower_memo.py``), building a method's model (``factory.py``) and loading the base LLM
(``loading.py``)."""
