"""ONNX exports of trained actors: the graph, its metadata, and the runtime session.

An export carries the policy's configuration as JSON under :data:`ONNX_METADATA_KEY`, a second
output with the Beta head's raw parameters (:class:`WithDistribution`), and, for a symmetric
policy, the reflection average inside the graph (:class:`ReflectionAverage`).
"""

from __future__ import annotations

import hashlib
import io
import json
import warnings
from pathlib import Path
from typing import Any

import torch

from psto_mj.perception.psto import PSTOConfig
from psto_mj.perception.reflection import PROPRIO_SIGNS, mirror_columns, plain_rows

ONNX_METADATA_KEY = "psto_mj"


def export_model(module: torch.nn.Module, info: dict[str, Any], reflect: PSTOConfig | None = None) -> Any:
    """``module`` (an actor's plain-tensor export module, ``actor.as_onnx()``) as an ONNX model with
    inputs ``obs`` [, ``psto``], outputs ``actions`` and, for a Beta head, ``distribution`` (the raw
    parameters before softplus), and ``info`` as its psto_mj metadata. ``reflect``: the PSTO grid
    of an actor to average with its left-right reflection inside the graph
    (:class:`ReflectionAverage`)."""
    import onnx

    wrapper = WithDistribution(module if reflect is None else ReflectionAverage(module, reflect))
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation chatter
        torch.onnx.export(
            wrapper,
            wrapper.get_dummy_inputs(),
            buf,
            export_params=True,
            opset_version=18,
            input_names=wrapper.input_names,
            output_names=wrapper.output_names,
            dynamic_axes={n: {0: "batch"} for n in (*wrapper.input_names, *wrapper.output_names)},
            dynamo=False,
        )
    model = onnx.load_from_string(buf.getvalue())
    entry = model.metadata_props.add()
    entry.key, entry.value = ONNX_METADATA_KEY, json.dumps(info)
    return model


class WithDistribution(torch.nn.Module):
    """rsl-rl's export wrapper with a second output: what its MLP hands the distribution head (the
    Beta parameters before softplus), kept by a forward hook, so an ONNX policy can tell saturated
    and near-uniform actions apart as the torch one does."""

    def __init__(self, inner: torch.nn.Module) -> None:
        super().__init__()
        self.inner = inner
        self._raw: torch.Tensor | None = None
        head = type(getattr(inner, "deterministic_output", None)).__name__
        self.has_distribution = "Beta" in head and hasattr(inner, "mlp")
        if self.has_distribution:
            inner.mlp.register_forward_hook(self._keep)
        self.input_names = inner.input_names
        self.output_names = [*inner.output_names] + (["distribution"] if self.has_distribution else [])

    def _keep(self, module: Any, inputs: Any, output: torch.Tensor) -> None:
        self._raw = output

    def get_dummy_inputs(self) -> Any:
        return self.inner.get_dummy_inputs()

    def forward(self, *inputs: torch.Tensor) -> Any:
        out = self.inner(*inputs)
        if not self.has_distribution:
            return out
        plain_rows = getattr(self.inner, "plain_rows", None)  # a reflection average ran 2N rows
        return out, (plain_rows(self._raw) if plain_rows else self._raw)


class ReflectionAverage(torch.nn.Module):
    """A PSTO actor's export module averaged with its left-right reflection, in one graph: the
    torch form of :attr:`~psto_mj.policies.learned.LearnedPolicy.symmetric`, from the same column
    map and sign vector (:mod:`psto_mj.perception.reflection`)."""

    def __init__(self, inner: torch.nn.Module, psto: PSTOConfig) -> None:
        super().__init__()
        self.inner = inner
        self.register_buffer("columns", torch.as_tensor(mirror_columns(psto), dtype=torch.long))
        self.register_buffer("signs", torch.from_numpy(PROPRIO_SIGNS.copy()))
        self.register_buffer("command_signs", torch.tensor([1.0, -1.0]))
        # What WithDistribution hooks and reads, as the plain export module has them.
        for name in ("mlp", "deterministic_output"):
            if hasattr(inner, name):
                setattr(self, name, getattr(inner, name))
        self.input_names, self.output_names = inner.input_names, inner.output_names

    def get_dummy_inputs(self) -> Any:
        return self.inner.get_dummy_inputs()

    plain_rows = staticmethod(plain_rows)  # what WithDistribution keeps of the 2N rows' outputs

    def forward(self, obs: torch.Tensor, psto: torch.Tensor) -> torch.Tensor:
        both = self.inner(
            torch.cat([obs, obs * self.signs]), torch.cat([psto, psto.index_select(-1, self.columns)])
        )
        pair = both.reshape(2, -1, both.shape[-1])
        return 0.5 * (pair[0] + pair[1] * self.command_signs)


def onnx_info(model: Any) -> dict[str, Any] | None:
    """The psto_mj metadata of an ONNX model, or None."""
    meta = {p.key: p.value for p in model.metadata_props}
    return json.loads(meta[ONNX_METADATA_KEY]) if ONNX_METADATA_KEY in meta else None


def session(model: Any) -> Any:
    """An ONNX Runtime session on one thread (batch-1 inference: more threads only synchronise)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes (what an export records of the checkpoint it came from)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()
