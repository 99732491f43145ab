"""The paper's training objective: L_h (Eq. 1), L_sub (Eq. 2) and the action loss."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from compiler.batch import Batch
from compiler.config import LossConfig
from compiler.model import ModelOutput
from compiler.plan import HeadPlan, Plan
from compiler.text import tokens_in_span


@dataclass
class LossTerms:
    """The weighted total and every term, for logging."""

    total: torch.Tensor
    hierarchy: torch.Tensor
    subtask: dict[str, torch.Tensor]
    action: torch.Tensor

    def scalars(self) -> dict[str, float]:
        """Plain floats: `total`, `hierarchy`, `action` and `subtask/<Module>`."""
        values = {
            "total": float(self.total.detach()),
            "hierarchy": float(self.hierarchy.detach()),
            "action": float(self.action.detach()),
        }
        values.update({f"subtask/{k}": float(v.detach()) for k, v in self.subtask.items()})
        return values


def attention_targets(plan: Plan, batch: Batch, output: ModelOutput) -> dict[str, torch.Tensor]:
    """Per module, the keys Eq. 1 pulls its attention onto: B x tokens, True = target.

    The target is the module's allowed keys; a focused source (`Image@label`,
    `Lang@label`) narrows, per sample, to the patch holding the module's point2d
    label or to the instruction tokens that spell its category label. A sample
    without that label keeps the whole source.
    """
    size, tokens = output.token_valid.shape
    device = output.token_valid.device
    targets = {}
    for target in plan.targets:
        keys = torch.zeros(tokens, dtype=torch.bool, device=device)
        keys[list(target.keys)] = True
        mask = keys.unsqueeze(0).repeat(size, 1) & output.token_valid
        for focus in target.focus:
            narrowed = _focus_rows(plan, batch, output, target.module, focus.source, focus.kind)
            if narrowed is None:
                continue
            rows, local = narrowed
            block = slice(focus.start, focus.start + focus.count)
            if rows:
                mask[rows, block] = False
                mask[rows, [focus.start + i for i in local]] = True
        targets[target.module] = mask
    return targets


def _focus_rows(
    plan: Plan, batch: Batch, output: ModelOutput, module: str, source: str, kind: str
) -> tuple[list[int], list[int]] | None:
    """(rows, token offsets within the source): one (row, offset) pair per target token."""
    if module not in batch.labels:
        return None
    present = batch.present.get(module)
    rows: list[int] = []
    local: list[int] = []
    if kind == "patch":
        image = plan.input(source).type
        columns = image.width // image.patch  # type: ignore[union-attr]
        patch_rows = image.height // image.patch  # type: ignore[union-attr]
        points = batch.labels[module].detach().cpu()
        for row in range(points.shape[0]):
            if present is not None and not bool(present[row]):
                continue
            u, v = float(points[row, 0]), float(points[row, 1])
            column = min(max(int(u // image.patch), 0), columns - 1)  # type: ignore[union-attr]
            line = min(max(int(v // image.patch), 0), patch_rows - 1)  # type: ignore[union-attr]
            rows.append(row)
            local.append(line * columns + column)
        return rows, local
    spans = batch.label_spans.get(module)
    tokenized = output.tokenized.get(source)
    if spans is None or tokenized is None:
        return None
    for row, span in enumerate(spans):
        if span is None or (present is not None and not bool(present[row])):
            continue
        for index in tokens_in_span(tokenized[row].spans, span):
            rows.append(row)
            local.append(index)
    return rows, local


def module_hierarchy_loss(weights: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. 1 for one module: (attention mass on target - 1)^2, averaged over heads -> B.

    weights B x heads x tokens (rows sum to 1), target B x tokens (bool).
    """
    mass = (weights * target.unsqueeze(1).to(weights.dtype)).sum(dim=-1)
    return ((mass - 1.0) ** 2).mean(dim=1)


def hierarchy_loss(
    attention: dict[str, torch.Tensor], targets: dict[str, torch.Tensor]
) -> torch.Tensor:
    """L_h: the sum over modules of Eq. 1, averaged over the batch."""
    terms = [module_hierarchy_loss(attention[m], targets[m]) for m in targets if m in attention]
    if not terms:
        raise ValueError("L_h needs attention weights: call the model with need_attention=True")
    return torch.stack(terms).sum(dim=0).mean()


def head_loss(
    head: HeadPlan, prediction: torch.Tensor, label: torch.Tensor, present: torch.Tensor | None
) -> torch.Tensor:
    """The head's loss by type: cross-entropy, L1 (point2d in image units, action), MSE."""
    if present is not None and not bool(present.all()):
        if not bool(present.any()):
            return prediction.sum() * 0.0
        prediction, label = prediction[present], label[present]
    if head.type == "category":
        return F.cross_entropy(prediction, label.long())
    if head.type == "point2d":
        # Image-relative units, so the loss does not grow with the image size.
        scale = prediction.new_tensor(head.scale or (1, 1))
        return F.l1_loss(prediction / scale, label / scale)
    if head.type == "vector":
        return F.mse_loss(prediction, label)
    return F.l1_loss(prediction, label)


def weighted_action_loss(
    head: HeadPlan,
    prediction: torch.Tensor,
    label: torch.Tensor,
    present: torch.Tensor | None,
    config: LossConfig,
) -> torch.Tensor:
    """L1 with per-element weights: the dimension's weight times 1 + k * |label|.

    Normalised by the weights' sum, so the action term keeps its scale beside L_h and
    L_sub and only the balance within it moves (toward the rare, large actions).
    """
    if present is not None and not bool(present.all()):
        if not bool(present.any()):
            return prediction.sum() * 0.0
        prediction, label = prediction[present], label[present]
    weights = torch.ones_like(label)
    if config.action_dim_weights:
        weights = weights * _per_element(
            head, label, config.action_dim_weights, "action_dim_weights"
        )
    k: torch.Tensor | float = config.magnitude_weights[0]
    if config.magnitude_per_dim:
        k = _per_element(head, label, config.magnitude_weights, "action_magnitude_weight")
    weights = weights * (1.0 + k * label.detach().abs())
    return (weights * (prediction - label).abs()).sum() / weights.sum().clamp_min(1e-12)


def _per_element(
    head: HeadPlan, label: torch.Tensor, per_dim: tuple[float, ...], name: str
) -> torch.Tensor:
    """One value per action dimension, tiled over the chunk's steps."""
    if len(per_dim) != head.step_dim:
        raise ValueError(
            f"LossConfig.{name} has {len(per_dim)} weights "
            f"but `{head.module}` predicts {head.step_dim} action dimensions"
        )
    # Chunks are step-major: element t * step_dim + d is dimension d of step t.
    return label.new_tensor(per_dim).repeat(head.horizon)


def compute_losses(
    plan: Plan,
    output: ModelOutput,
    batch: Batch,
    config: LossConfig | None = None,
    step: int | None = None,
) -> LossTerms:
    """L_h + L_sub + the action loss, weighted by `config` (and its curriculum at `step`)."""
    config = config or LossConfig()
    hierarchy_weight, subtask_weight, action_weight = (
        config.weights_at(step) if step is not None else config.weights_at(1 << 62)
    )
    zero = output.slots.new_zeros(())
    hierarchy = zero
    if plan.losses.hierarchy and hierarchy_weight > 0:
        hierarchy = hierarchy_loss(output.attention, attention_targets(plan, batch, output))
    subtask: dict[str, torch.Tensor] = {}
    action = zero
    for head in plan.heads:
        if head.module not in batch.labels:
            continue
        arguments = (
            head,
            output.predictions[head.module],
            batch.labels[head.module],
            batch.present.get(head.module),
        )
        if head.output and config.weighs_action_elements:
            loss = weighted_action_loss(*arguments, config)
        else:
            loss = head_loss(*arguments)
        if head.output:
            action = loss
        else:
            subtask[head.module] = loss
    # A term whose weight is 0 stays out of the graph: its parameters get no gradient
    # at all, so the optimiser leaves them alone (no weight decay either).
    weighted = [
        weight * term
        for weight, term in (
            (hierarchy_weight, hierarchy),
            (subtask_weight, torch.stack(list(subtask.values())).sum() if subtask else zero),
            (action_weight, action),
        )
        if weight > 0 and term.requires_grad
    ]
    total = torch.stack(weighted).sum() if weighted else zero
    return LossTerms(total, hierarchy, subtask, action)


def needs_attention(plan: Plan, config: LossConfig, step: int | None = None) -> bool:
    """Whether the forward pass must return attention weights (for L_h)."""
    weight = config.weights_at(step if step is not None else 1 << 62)[0]
    return plan.losses.hierarchy and weight > 0
