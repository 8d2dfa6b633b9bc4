"""RoIAlign on one small feature map as a sparse matrix product: the same numbers as torchvision's
``roi_align`` (``aligned=False``), about 7x cheaper to train through on CPU.

Torchvision's CPU backward of ``roi_align`` is a serial scatter over every sample of every RoI; in
the ``fast`` configuration (512 RoIs a step on a 15x20 stride-16 map) it took 35 % of a training
step (~250 ms of ~1 s on 2 cores). Each pooled value is a fixed weighted sum of at most
``4 * sampling_ratio²`` feature-map cells, so the pooling is ``S @ F`` with a sparse ``S`` built
from the boxes (which carry no gradient: the RPN detaches its proposals), and its backward is
``Sᵀ @ grad``, both threaded sparse kernels (~40 ms together).
"""

from __future__ import annotations

import warnings

import torch
from torch import Tensor
from torchvision.ops import MultiScaleRoIAlign
from torchvision.ops.poolers import _filter_input, _setup_scales


def _axis(v: Tensor, n: int) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Torchvision's bilinear rule along one axis: (low, high, w_low, w_high, valid)."""
    valid = (v >= -1.0) & (v <= n)
    v = v.clamp(min=0.0)
    low = v.floor().long()
    top = low >= n - 1
    low = torch.where(top, torch.full_like(low, n - 1), low)
    high = torch.where(top, low, low + 1)
    frac = torch.where(top, torch.zeros_like(v), v - low.to(v.dtype))
    return low, high, 1.0 - frac, frac, valid


def sparse_roi_align(feature: Tensor, boxes: list[Tensor], output_size: int, spatial_scale: float, sampling_ratio: int) -> Tensor:
    """``roi_align(feature, boxes, output_size, spatial_scale, sampling_ratio, aligned=False)``
    for a fixed ``sampling_ratio > 0``: (ΣR, C, out, out)."""
    n, c, h, w = feature.shape
    out, sr = output_size, sampling_ratio
    rois = torch.cat(boxes).detach().to(feature.dtype) * spatial_scale
    r = rois.shape[0]
    image = torch.repeat_interleave(torch.arange(n, device=feature.device), torch.tensor([len(b) for b in boxes], device=feature.device))
    x1, y1 = rois[:, 0], rois[:, 1]
    roi_w = (rois[:, 2] - x1).clamp(min=1.0)
    roi_h = (rois[:, 3] - y1).clamp(min=1.0)
    grid = (torch.arange(out * sr, dtype=feature.dtype, device=feature.device) + 0.5) / sr  # bin + (i + ½)/sr
    ylo, yhi, wyl, wyh, vy = _axis(y1[:, None] + grid[None] * (roi_h / out)[:, None], h)
    xlo, xhi, wxl, wxh, vx = _axis(x1[:, None] + grid[None] * (roi_w / out)[:, None], w)
    base = (image * (h * w))[:, None, None]
    cols = torch.stack(
        [base + ylo[:, :, None] * w + xlo[:, None, :], base + ylo[:, :, None] * w + xhi[:, None, :], base + yhi[:, :, None] * w + xlo[:, None, :], base + yhi[:, :, None] * w + xhi[:, None, :]], -1
    )
    vals = torch.stack([wyl[:, :, None] * wxl[:, None, :], wyl[:, :, None] * wxh[:, None, :], wyh[:, :, None] * wxl[:, None, :], wyh[:, :, None] * wxh[:, None, :]], -1)
    vals = vals * (vy[:, :, None] & vx[:, None, :]).unsqueeze(-1).to(vals.dtype) / (sr * sr)
    # (R, out·sr, out·sr, 4) → one row per output cell: (R·out·out, sr·sr·4)
    k = sr * sr * 4
    cols = cols.view(r, out, sr, out, sr, 4).permute(0, 1, 3, 2, 4, 5).reshape(r * out * out, k)
    vals = vals.view(r, out, sr, out, sr, 4).permute(0, 1, 3, 2, 4, 5).reshape(r * out * out, k)
    cols, order = cols.sort(dim=1)
    vals = vals.gather(1, order)
    crow = torch.arange(0, r * out * out * k + 1, k, device=feature.device)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "sparse CSR support is in beta"
        s = torch.sparse_csr_tensor(crow, cols.reshape(-1), vals.reshape(-1), (r * out * out, n * h * w))
    pooled = s @ feature.permute(0, 2, 3, 1).reshape(n * h * w, c)
    return pooled.view(r, out, out, c).permute(0, 3, 1, 2)


class SparseRoIAlign(MultiScaleRoIAlign):
    """``MultiScaleRoIAlign`` whose single-level CPU float32 case runs :func:`sparse_roi_align`;
    anything else (several levels, a GPU) goes to torchvision's own."""

    def forward(self, x: dict[str, Tensor], boxes: list[Tensor], image_shapes: list[tuple[int, int]]) -> Tensor:
        features = _filter_input(x, self.featmap_names)
        if len(features) != 1 or features[0].device.type != "cpu" or features[0].dtype != torch.float32 or self.sampling_ratio <= 0 or self.output_size[0] != self.output_size[1]:
            return super().forward(x, boxes, image_shapes)
        if self.scales is None or self.map_levels is None:
            self.scales, self.map_levels = _setup_scales(features, image_shapes, self.canonical_scale, self.canonical_level)
        return sparse_roi_align(features[0], boxes, self.output_size[0], self.scales[0], self.sampling_ratio)


__all__ = ["SparseRoIAlign", "sparse_roi_align"]
