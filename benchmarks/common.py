"""Helpers shared by the benchmark scripts: the models they time, the machine's matmul
rate, peak memory, and the table/JSON output.

The t5-small architecture is built from its published config with random weights (the
weights cannot be downloaded here and do not change the cost of a step). Its tokenizer is
a byte-level BPE trained on the data set's own texts, so that sequence lengths are those
of a real subword vocabulary rather than of the 320-token test tokenizer.
"""
from __future__ import annotations

import json
import math
import os
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
T5_SMALL = dict(d_model=512, d_ff=2048, d_kv=64, num_layers=6, num_decoder_layers=6, num_heads=8,
                vocab_size=32128, relative_attention_num_buckets=32, feed_forward_proj="relu",
                dropout_rate=0.1, tie_word_embeddings=True, pad_token_id=0, eos_token_id=1,
                decoder_start_token_id=0)


def load_data():
    """CLANT where it is found (``$CROSSLLM_DATA`` or ../shared/CLANT), else the synthetic set."""
    from crossllm.data import load_dataset

    for root in (os.environ.get("CROSSLLM_DATA"), ROOT.parent / "shared" / "CLANT"):
        if root and (Path(root) / "actionstcnoexc.txt").is_file():
            return load_dataset(str(root)), str(root)
    return load_dataset("synthetic"), "synthetic"


def data_tokenizer(dataset, vocab_size: int = 8000):
    """A T5-like tokenizer (EOS appended, pad 0, EOS 1) trained on every text of ``dataset``."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers
    from transformers import PreTrainedTokenizerFast

    from crossllm.adapters.t5 import T5Adapter
    from crossllm.tasks.signals import SIGNAL_PROMPTS

    # T5's translate prompt once per model type it covers (t5, mt5), as the former per-type
    # prompt table listed it: how often a text occurs changes the BPE merges, hence the ids
    texts = list(SIGNAL_PROMPTS.values()) + [T5Adapter.translate_prompt for _ in T5Adapter.model_types]
    for s in dataset.samples:
        texts += [s.sentence, s.translation, *s.descriptions]
    tok = Tokenizer(models.BPE(unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=True)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=["<pad>", "</s>", "<unk>"],
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False)
    tok.train_from_iterator(texts, trainer=trainer)
    tok.post_processor = processors.TemplateProcessing(single="$A </s>", special_tokens=[("</s>", 1)])
    return PreTrainedTokenizerFast(tokenizer_object=tok, pad_token="<pad>", eos_token="</s>", unk_token="<unk>")


def t5_small_dir(dataset, directory: Path, seed: int = 0) -> Path:
    """Write a random-weight model with t5-small's exact architecture (60.5 M parameters)."""
    import transformers as tf

    directory = Path(directory)
    if (directory / "config.json").is_file():
        return directory
    torch.manual_seed(seed)
    tf.T5ForConditionalGeneration(tf.T5Config(**T5_SMALL)).save_pretrained(directory)
    data_tokenizer(dataset).save_pretrained(directory)
    return directory


def model_dirs(names: list[str], dataset, work: Path) -> dict[str, str]:
    """Benchmark name -> what ``CrossModel.from_pretrained`` loads."""
    from crossllm.testing import build_tiny_llm

    known = ("t5-small", "tiny-t5", "tiny-llama", "smollm2")
    out = {}
    for name in names:
        if name == "t5-small":
            out[name] = str(t5_small_dir(dataset, work / "t5-small-arch"))
        elif name in ("tiny-t5", "tiny-llama"):  # crossllm.testing's tiny models, written once
            d = work / name
            out[name] = str(d if (d / "config.json").is_file() else build_tiny_llm(name.removeprefix("tiny-"), d))
        elif name == "smollm2":
            out[name] = "smollm2-135m-instruct"
        else:
            raise SystemExit(f"unknown model {name!r}; valid: {', '.join(known)}")
    return out


def matmul_rate(n: int = 2048, repeats: int = 10, device: str = "cpu") -> float:
    """This machine's fp32 matmul rate in FLOP/s, from the fastest of ``repeats`` square
    ``n``-sized products (the BLAS library's best case; the fastest, as the others mostly
    measure other processes sharing the cores). On ``cuda``: the GPU's, TF32 as torch allows it."""
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    for _ in range(2):
        a @ b
    times = []
    for _ in range(repeats):
        sync(device)
        t0 = time.perf_counter()
        a @ b
        sync(device)
        times.append(time.perf_counter() - t0)
    return 2 * n ** 3 / min(times)


def sync(device=None) -> None:
    """Wait for the GPU's queued work (a no-op on CPU), so that wall times cover it."""
    if torch.cuda.is_available() and torch.device(device or "cuda").type == "cuda" and torch.cuda.is_initialized():
        torch.cuda.synchronize()


def _lstm_flops(input_shape, w_ih, w_hh, *args, **kwargs) -> int:
    """One fused LSTM layer over a sequence: a (4H x (I + H)) matmul per step and sample."""
    rows = math.prod(input_shape[:-1])  # steps x batch, whatever the layout
    return 2 * rows * w_ih[0] * (w_ih[1] + w_hh[1])


def _lstm_backward_flops(*args, **kwargs) -> int:
    return 2 * _lstm_flops(*args)  # gradients of the inputs/state and of both weights


class FlopCount:
    """Context manager: FLOPs executed inside it (matmuls, convolutions, attention and the
    fused CPU LSTM layer, which torch's table lacks), counted by ``torch.utils.flop_counter``.
    Elementwise work is not counted, so the floor is optimistic."""

    def __enter__(self):
        from torch.utils.flop_counter import FlopCounterMode

        self.mode = FlopCounterMode(display=False, custom_mapping={
            torch.ops.aten.mkldnn_rnn_layer: _lstm_flops,
            torch.ops.aten.mkldnn_rnn_layer_backward: _lstm_backward_flops})
        self.mode.__enter__()
        return self

    def __exit__(self, *exc):
        self.mode.__exit__(*exc)
        self.total = self.mode.get_total_flops()


def peak_memory() -> dict[str, float]:
    """Peak resident memory of this process (and CUDA's max allocated, if a GPU is used), MiB."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / (1024 if sys.platform != "darwin" else 1024 ** 2)
    out = {"peak_rss_mib": round(rss, 1)}
    if torch.cuda.is_available():
        out["cuda_max_allocated_mib"] = round(torch.cuda.max_memory_allocated() / 2 ** 20, 1)
    return out


def machine() -> dict:
    return {"platform": platform.platform(), "python": platform.python_version(), "torch": torch.__version__,
            "threads": torch.get_num_threads(), "cpus": os.cpu_count(),
            "load_avg_1m": round(os.getloadavg()[0], 2),
            "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None}


def median(values: list[float]) -> float:
    return statistics.median(values)


def print_table(rows: list[dict], columns: list[str]) -> None:
    cells = [[_fmt(r.get(c)) for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(columns)]
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths)))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths)))


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def write_json(path: str | Path, data: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote {path}")


def timed_steps(trainer, signal: str, steps: int, warmup: int = 1) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of ``steps`` ``train_step`` calls drawing only ``signal``, after
    ``warmup`` untimed ones (allocator, lazy init). The trainer keeps drawing only it."""
    trainer.probs = {s: float(s == signal) for s in trainer.signals}
    for _ in range(warmup):
        trainer.train_step()
    wall, cpu = [], []
    for _ in range(steps):
        sync()
        c0, t0 = time.process_time(), time.perf_counter()
        trainer.train_step()
        sync()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return wall, cpu
