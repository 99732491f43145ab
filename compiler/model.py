"""The generic modular-attention transformer: one model for any plan.

The code knows token and head *types*, never module names: every name comes from
the plan and only keys parameters, so that reuse can map them between hierarchies:

- `inputs.<Input>.*`   the encoder of an input;
- `modules.<Module>.*` the module's slot embedding and its query conditioning;
- `layers.<i>.*`       attention layer i (1-based, as in the plan);
- `heads.<Module>.*`   the module's prediction head.

At layer i only the slots of the modules whose layer is i are queries; they read
[input tokens; slots] under the plan's mask. Every other slot keeps its value, which
is what the plan's self-only rows mean, computed exactly instead of approximately.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from compiler.config import ModelConfig
from compiler.encoders import InputEncoder, TextEncoder, build_encoder
from compiler.plan import HeadPlan, Plan
from compiler.text import Tokenized

# Every token has a kind; the kind embedding table is the same for every plan.
TOKEN_KINDS: tuple[str, ...] = (
    "input:text",
    "input:image",
    "input:vector",
    "module:category",
    "module:point2d",
    "module:vector",
    "module:action",
    "module:latent",
)
_KIND_INDEX = {kind: index for index, kind in enumerate(TOKEN_KINDS)}

Inputs = dict[str, "torch.Tensor | list[str]"]


class Named(nn.Module):
    """A container of sub-modules keyed by hierarchy names.

    nn.ModuleDict refuses keys that shadow nn.Module attributes (a module called
    `train` or `half`); names here come from users, so store them directly.
    """

    def __init__(self, items: dict[str, nn.Module] | None = None) -> None:
        super().__init__()
        for name, item in (items or {}).items():
            self._modules[name] = item

    def __getitem__(self, name: str) -> Any:
        return self._modules[name]

    def __contains__(self, name: object) -> bool:
        return name in self._modules

    def keys(self) -> list[str]:
        """The names, in insertion order."""
        return list(self._modules)


class ModuleSlot(nn.Module):
    """A module's learned slot embedding and the maps that condition its query."""

    def __init__(self, width: int, module_sources: tuple[str, ...]) -> None:
        super().__init__()
        self.slot = nn.Parameter(torch.randn(width) * 0.02)
        # q = W_q . LN(slot + sum_s W_s . slot_s): a localiser must know what it looks for.
        self.condition = Named(
            {name: nn.Linear(width, width, bias=False) for name in module_sources}
        )


class Head(nn.Module):
    """A module's prediction head: LN -> MLP -> its output width."""

    def __init__(self, width: int, head: HeadPlan) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, width), nn.GELU(), nn.Linear(width, head.dim))
        scale = head.scale if head.type == "point2d" and head.scale is not None else (1, 1)
        self.register_buffer("scale", torch.tensor(scale, dtype=torch.float32), persistent=False)
        self.head_type = head.type

    def forward(self, slot: torch.Tensor) -> torch.Tensor:
        """Head output: logits, pixels (point2d) or reals."""
        out = self.mlp(self.norm(slot))
        if self.head_type == "point2d":
            # The MLP predicts image-relative coordinates; report pixels.
            return out * self.scale
        return out


class AttentionLayer(nn.Module):
    """One pre-norm block: active slot queries over [inputs; slots], residual, FFN."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        width = config.width
        self.heads = config.heads
        self.norm_query = nn.LayerNorm(width)
        self.norm_memory = nn.LayerNorm(width)
        self.kind_embedding = nn.Embedding(len(TOKEN_KINDS), width)
        self.query = nn.Linear(width, width)
        self.key = nn.Linear(width, width)
        self.value = nn.Linear(width, width)
        self.out = nn.Linear(width, width)
        self.norm_ffn = nn.LayerNorm(width)
        self.ffn = nn.Sequential(
            nn.Linear(width, config.hidden),
            nn.GELU(),
            nn.Dropout(config.dropout),
            nn.Linear(config.hidden, width),
        )
        self.dropout = nn.Dropout(config.dropout)

    def forward(
        self,
        query_input: torch.Tensor,
        residual: torch.Tensor,
        memory: torch.Tensor,
        kinds: torch.Tensor,
        mask: torch.Tensor,
        need_weights: bool,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """New values of the active slots, and the attention weights if asked for.

        query_input B x A x W, residual B x A x W, memory B x C x W, kinds C,
        mask B x 1 x A x C (True = may attend). Weights: B x heads x A x C.
        """
        batch, active, width = query_input.shape
        columns = memory.shape[1]
        head_width = width // self.heads
        memory = self.norm_memory(memory) + self.kind_embedding(kinds)
        q = self.query(self.norm_query(query_input)).view(batch, active, self.heads, head_width)
        k = self.key(memory).view(batch, columns, self.heads, head_width)
        v = self.value(memory).view(batch, columns, self.heads, head_width)
        q, k, v = q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2)
        weights = None
        if need_weights:
            attended, weights = explicit_attention(q, k, v, mask)
        else:
            attended = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        attended = attended.transpose(1, 2).reshape(batch, active, width)
        hidden = residual + self.dropout(self.out(attended))
        hidden = hidden + self.dropout(self.ffn(self.norm_ffn(hidden)))
        return hidden, weights


def explicit_attention(
    q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """softmax(q k^T / sqrt(d)) v with a boolean mask, returning the weights too."""
    scores = q @ k.transpose(-2, -1) / (q.shape[-1] ** 0.5)
    scores = scores.masked_fill(~mask, float("-inf"))
    weights = scores.softmax(dim=-1)
    return weights @ v, weights


@dataclass
class ModelOutput:
    """What one forward pass gives the losses and the user."""

    predictions: dict[str, torch.Tensor]  # per module with a head
    slots: torch.Tensor  # B x modules x width: each module's output o_n
    attention: dict[str, torch.Tensor]  # per module, at its own layer: B x heads x tokens
    token_valid: torch.Tensor  # B x tokens: False for padding
    tokenized: dict[str, list[Tokenized]]  # per text input: tokens and character spans
    layer_slots: list[torch.Tensor] | None = None  # with keep_layers: slots after each layer


class PlanModel(nn.Module):
    """The transformer a plan describes: encoders, slots, masked layers and heads."""

    def __init__(self, plan: Plan, config: ModelConfig) -> None:
        super().__init__()
        self.plan = plan
        self.config = config
        width = config.width
        module_names = [m.name for m in plan.modules]
        self.inputs = Named({item.name: build_encoder(item, config) for item in plan.inputs})
        # `modules` is a method of nn.Module, so register the container under that
        # name by hand; the parameter names are what reuse plans rely on.
        self._modules["modules"] = Named(
            {m.name: ModuleSlot(width, m.module_sources) for m in plan.modules}
        )
        self.layers = Named({str(layer.index): AttentionLayer(config) for layer in plan.layers})
        self.heads = Named({head.module: Head(width, head) for head in plan.heads})

        index = {name: i for i, name in enumerate(module_names)}
        self._module_index = index
        module_sources = {m.name: m.module_sources for m in plan.modules}
        kinds = [
            _KIND_INDEX[f"input:{item.type.kind}"]
            for item in plan.inputs
            for _ in range(item.count)
        ]
        kinds += [_KIND_INDEX[f"module:{m.type.kind}"] for m in plan.modules]
        self.register_buffer("token_kinds", torch.tensor(kinds, dtype=torch.long), persistent=False)
        self._layer_specs: list[tuple[str, list[str], list[tuple[str, str]]]] = []
        for layer in plan.layers:
            rows = [index[name] for name in layer.active]
            mask = torch.tensor(layer.mask, dtype=torch.bool)[rows]
            # Only the columns some active row may read take part (all of them without a mask).
            columns = torch.nonzero(mask.any(dim=0)).flatten()
            name = str(layer.index)
            self.register_buffer(
                f"_rows_{name}", torch.tensor(rows, dtype=torch.long), persistent=False
            )
            self.register_buffer(f"_columns_{name}", columns, persistent=False)
            self.register_buffer(f"_mask_{name}", mask[:, columns], persistent=False)
            pairs = [
                (module, source) for module in layer.active for source in module_sources[module]
            ]
            self._layer_specs.append((name, list(layer.active), pairs))

    @property
    def module_slots(self) -> Named:
        """The per-module parameters (`modules.<Name>.*`)."""
        container = self._modules["modules"]
        assert isinstance(container, Named)
        return container

    def token_kinds_at(self, columns: torch.Tensor) -> torch.Tensor:
        """The kind index of each token in `columns`."""
        kinds = self.get_buffer("token_kinds")
        return kinds[columns]

    def text_encoders(self) -> dict[str, TextEncoder]:
        """The encoders of the text inputs, by input name."""
        return {
            name: enc
            for name in self.inputs.keys()
            if isinstance(enc := self.inputs[name], TextEncoder)
        }

    def encode_inputs(
        self, inputs: Inputs
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, list[Tokenized]]]:
        """Input tokens B x T_in x W, their validity, and the tokenization of text inputs."""
        tokens, valid, tokenized = [], [], {}
        for item in self.plan.inputs:
            if item.name not in inputs:
                raise KeyError(
                    f"the batch has no input `{item.name}`; the plan needs "
                    + ", ".join(f"`{i.name}`" for i in self.plan.inputs)
                )
            encoder: InputEncoder = self.inputs[item.name]
            value = inputs[item.name]
            item_tokens, item_valid = encoder.encode(value)
            if isinstance(encoder, TextEncoder):
                tokenized[item.name] = encoder.tokenize(list(value))
            tokens.append(item_tokens)
            valid.append(item_valid)
        return torch.cat(tokens, dim=1), torch.cat(valid, dim=1), tokenized

    def forward(
        self, inputs: Inputs, need_attention: bool = False, keep_layers: bool = False
    ) -> ModelOutput:
        """Run the plan on a batch of inputs (text inputs take lists of instructions).

        need_attention: compute attention weights explicitly and return each module's
        at its own layer (for L_h and inspection); otherwise use fused SDPA.
        keep_layers: also return every slot after every layer.
        """
        input_tokens, input_valid, tokenized = self.encode_inputs(inputs)
        batch = input_tokens.shape[0]
        slot_table = torch.stack([self.module_slots[m.name].slot for m in self.plan.modules])
        slots = slot_table.unsqueeze(0).expand(batch, -1, -1)
        token_valid = torch.cat(
            [
                input_valid,
                torch.ones(
                    batch, len(self.plan.modules), dtype=torch.bool, device=input_valid.device
                ),
            ],
            dim=1,
        )
        attention: dict[str, torch.Tensor] = {}
        layer_slots: list[torch.Tensor] | None = [] if keep_layers else None
        for name, active, pairs in self._layer_specs:
            rows: torch.Tensor = getattr(self, f"_rows_{name}")
            columns: torch.Tensor = getattr(self, f"_columns_{name}")
            mask: torch.Tensor = getattr(self, f"_mask_{name}")
            residual = slots[:, rows]
            query_input = residual + self._conditioning(slots, active, pairs)
            memory = torch.cat([input_tokens, slots], dim=1)[:, columns]
            # Padding never takes part; every row keeps a real key (text has a start token).
            full_mask = (mask.unsqueeze(0) & token_valid[:, columns].unsqueeze(1)).unsqueeze(1)
            layer: AttentionLayer = self.layers[name]
            updated, weights = layer(
                query_input,
                residual,
                memory,
                self.token_kinds_at(columns),
                full_mask,
                need_attention,
            )
            slots = slots.index_copy(1, rows, updated)
            if layer_slots is not None:
                layer_slots.append(slots)
            if weights is not None:
                spread = weights.new_zeros(
                    batch, weights.shape[1], len(active), token_valid.shape[1]
                )
                spread[..., columns] = weights
                for position, module in enumerate(active):
                    attention[module] = spread[:, :, position]
        predictions = {
            module: self.heads[module](slots[:, self._module_index[module]])
            for module in self.heads.keys()
        }
        return ModelOutput(predictions, slots, attention, token_valid, tokenized, layer_slots)

    def _conditioning(
        self, slots: torch.Tensor, active: list[str], pairs: list[tuple[str, str]]
    ) -> torch.Tensor:
        """sum_s W_s . slot_s for each active module (zeros for modules without module sources)."""
        condition = slots.new_zeros(slots.shape[0], len(active), slots.shape[2])
        if not pairs:
            return condition
        position = {module: i for i, module in enumerate(active)}
        weights = torch.stack([self.module_slots[m].condition[s].weight for m, s in pairs])
        sources = slots[:, [self._module_index[s] for _, s in pairs]]  # B x P x W
        mapped = torch.einsum("bpw,pvw->bpv", sources, weights)
        targets = torch.tensor([position[m] for m, _ in pairs], device=slots.device)
        return condition.index_add(1, targets, mapped)


def build_model(plan: Plan, config: ModelConfig | None = None) -> PlanModel:
    """The generic model for a plan, initialised from `config.seed`."""
    config = config or ModelConfig()
    if config.seed is None:
        return PlanModel(plan, config)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        return PlanModel(plan, config)
