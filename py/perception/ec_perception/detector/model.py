"""The detector's networks: torchvision Faster R-CNN with a per-box yaw head (DESIGN §6).

Two configurations, both trained from scratch (no pretrained weights can be downloaded here):

- ``fast``: the small plain backbone measured in DESIGN §6 (one stride-16 map, 25–40 ms per frame on
  2 cores);
- ``r50fpn``: the paper's ResNet-50-FPN, several times slower per image.

Both run at the camera's native 320×240 (``min_size``/``max_size``): torchvision's defaults would
upsample to 1066×800 and run 8× slower. ``input="rgbd"`` adds depth as a 4th channel so that we can
measure whether a shape cue transfers across knob appearances better than colour alone;
``"rgbd-relief"`` adds as a 5th the depth's relief (``relief.py``: how far a pixel stands out of
the surface around it), the same for a bar on any front at any distance.

The yaw head regresses ``(cos 2ψ, sin 2ψ)``, never a raw angle: a parallel gripper is symmetric
under ψ → ψ + π, and the double angle makes both grasps the same target.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models.detection import FasterRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import resnet_fpn_backbone
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.roi_heads import RoIHeads, fastrcnn_loss
from torchvision.ops import MultiScaleRoIAlign

from .relief import relief
from .roi_align import SparseRoIAlign

CONFIGS = ("fast", "r50fpn")
INPUTS = ("rgb", "rgbd", "rgbd-relief")
#: Channels of each input: colour, depth, and the relief of the depth (``relief.py``).
INPUT_CHANNELS = {"rgb": 3, "rgbd": 4, "rgbd-relief": 5}
#: The camera's native size (DESIGN §7); the model is built for it.
IMAGE_SIZE = (240, 320)  # (height, width)
#: Depth is clipped to this range (m) and scaled to [0, 1]; the wrist camera sees a handle from
#: a few cm to ~1 m, and 0 (no depth) stays 0.
DEPTH_MAX_M = 1.5
_RGB_MEAN, _RGB_STD = [0.485, 0.456, 0.406], [0.229, 0.224, 0.225]
_DEPTH_MEAN, _DEPTH_STD = 0.3, 0.2
_RELIEF_MEAN, _RELIEF_STD = 0.15, 0.3


def _conv(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class FastBackbone(nn.Sequential):
    """4 stages of (stride-2 3×3, stride-1 3×3) at 16/32/64/128 ch, then a dilated 3×3 and a 3×3:
    one stride-16 map whose receptive field still covers the largest (~120 px) boxes."""

    def __init__(self, in_channels: int = 3):
        layers: list[nn.Module] = []
        cin = in_channels
        for c in (16, 32, 64, 128):
            layers += [_conv(cin, c, stride=2), _conv(c, c)]
            cin = c
        layers += [_conv(128, 128, dilation=2), _conv(128, 128)]
        super().__init__(*layers)
        self.out_channels = 128


class YawRoIHeads(RoIHeads):
    """Torchvision's box head plus a per-box ``(cos 2ψ, sin 2ψ)`` regressor.

    Training: the yaw loss (smooth-L1) is on the sampled positive proposals only, each matched to
    its ground truth by the same matcher as the box head (``select_training_samples``), so yaw
    never learns from background. Inference: the features are pooled again on the *final* boxes
    (after box regression and NMS), so the yaw belongs to the box that is returned, and each
    detection gets ``yaw_cs`` (N×2, unit length).
    """

    #: smooth-L1 transition point of the yaw loss
    yaw_beta = 0.1

    def __init__(self, *args, yaw_head: nn.Module, **kwargs):
        super().__init__(*args, **kwargs)
        self.yaw_head = yaw_head

    def _yaw(self, features: dict[str, torch.Tensor], boxes: list[torch.Tensor], image_shapes: list[tuple[int, int]]) -> torch.Tensor:
        x = self.box_head(self.box_roi_pool(features, boxes, image_shapes))
        return self.yaw_head(x)

    def forward(self, features, proposals, image_shapes, targets=None):
        if not self.training:
            result, losses = super().forward(features, proposals, image_shapes, targets)
            boxes = [r["boxes"] for r in result]
            if sum(len(b) for b in boxes) == 0:  # nothing detected: no pooling on zero boxes
                for r, b in zip(result, boxes):
                    r["yaw_cs"] = b.new_zeros((0, 2))
                return result, losses
            cs = F.normalize(self._yaw(features, boxes, image_shapes), dim=1, eps=1e-6)
            for r, c in zip(result, cs.split([len(b) for b in boxes])):
                r["yaw_cs"] = c
            return result, losses

        if targets is None or any("yaw" not in t for t in targets):
            raise ValueError("training targets need 'yaw' (radians) per box")
        proposals, matched_idxs, labels, regression_targets = self.select_training_samples(proposals, targets)
        x = self.box_head(self.box_roi_pool(features, proposals, image_shapes))
        class_logits, box_regression = self.box_predictor(x)
        loss_classifier, loss_box_reg = fastrcnn_loss(class_logits, box_regression, labels, regression_targets)

        target_yaw = []
        for t, idx, lab in zip(targets, matched_idxs, labels):
            yaw = t["yaw"].to(x.dtype)
            yaw = yaw[idx] if yaw.numel() else yaw.new_zeros(idx.shape)  # negatives: idx all 0, unused
            target_yaw.append(torch.where(lab > 0, yaw, torch.zeros_like(yaw)))
        positive = torch.cat(labels) > 0
        if positive.any():
            psi = torch.cat(target_yaw)[positive]
            target = torch.stack((torch.cos(2 * psi), torch.sin(2 * psi)), dim=1)
            loss_yaw = F.smooth_l1_loss(self.yaw_head(x[positive]), target, beta=self.yaw_beta)
        else:  # a batch of negatives: a zero that is still part of the graph
            loss_yaw = self.yaw_head(x[:1]).sum() * 0.0
        return [], {"loss_classifier": loss_classifier, "loss_box_reg": loss_box_reg, "loss_yaw": loss_yaw}


def _yaw_mlp(in_features: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_features, 128), nn.ReLU(inplace=True), nn.Linear(128, 2))


def _wider_stem(conv: nn.Conv2d, channels: int) -> nn.Conv2d:
    return nn.Conv2d(channels, conv.out_channels, conv.kernel_size, stride=conv.stride, padding=conv.padding, bias=conv.bias is not None)


def build_model(config: str, input: str = "rgb") -> FasterRCNN:
    """A fresh (randomly initialised) detector of ``config`` (``fast`` | ``r50fpn``) for ``input``
    (``rgb`` | ``rgbd`` | ``rgbd-relief``); the model file stores only its ``state_dict``, and this rebuilds it."""
    if config not in CONFIGS:
        raise ValueError(f"unknown detector config '{config}' (expected one of {', '.join(CONFIGS)})")
    if input not in INPUTS:
        raise ValueError(f"unknown detector input '{input}' (expected one of {', '.join(INPUTS)})")
    channels = INPUT_CHANNELS[input]
    mean = (_RGB_MEAN + [_DEPTH_MEAN, _RELIEF_MEAN])[:channels]
    std = (_RGB_STD + [_DEPTH_STD, _RELIEF_STD])[:channels]
    h, w = IMAGE_SIZE
    common = dict(
        min_size=min(h, w),
        max_size=max(h, w),
        image_mean=mean,
        image_std=std,
        rpn_pre_nms_top_n_train=300,
        rpn_post_nms_top_n_train=100,
        rpn_pre_nms_top_n_test=150,
        rpn_post_nms_top_n_test=50,
    )
    if config == "fast":
        backbone: nn.Module = FastBackbone(channels)
        anchors = AnchorGenerator(sizes=((16, 32, 64, 128),), aspect_ratios=((1.0,),))
        pool = SparseRoIAlign(["0"], 7, 2)  # torchvision's numbers, a fraction of its CPU backward
        representation = 256
        box_head = TwoMLPHead(128 * 7 * 7, representation)
        common["size_divisible"] = 16  # one stride-16 map: 240 needs no padding to 256
    else:
        backbone = resnet_fpn_backbone(backbone_name="resnet50", weights=None, norm_layer=nn.BatchNorm2d, trainable_layers=5)
        if channels != 3:
            backbone.body.conv1 = _wider_stem(backbone.body.conv1, channels)
        # One size per level ('0'..'3' at stride 4..32 and 'pool' at 64): 16–256 px boxes.
        anchors = AnchorGenerator(sizes=((16,), (32,), (64,), (128,), (256,)), aspect_ratios=((0.5, 1.0, 2.0),) * 5)
        pool = MultiScaleRoIAlign(["0", "1", "2", "3"], 7, 2)
        representation = 1024
        box_head = TwoMLPHead(backbone.out_channels * 7 * 7, representation)
    model = FasterRCNN(
        backbone,
        num_classes=None,
        rpn_anchor_generator=anchors,
        box_roi_pool=pool,
        box_head=box_head,
        box_predictor=FastRCNNPredictor(representation, 2),
        **common,
    )
    model.roi_heads = YawRoIHeads(
        pool,
        box_head,
        model.roi_heads.box_predictor,
        fg_iou_thresh=0.5,
        bg_iou_thresh=0.5,
        batch_size_per_image=64,
        positive_fraction=0.25,
        bbox_reg_weights=None,
        score_thresh=0.05,
        nms_thresh=0.5,
        detections_per_img=16,
        yaw_head=_yaw_mlp(representation),
    )
    return model


def to_input(rgb: np.ndarray, depth: np.ndarray | None, input: str) -> torch.Tensor:
    """The C×H×W float tensor the model takes: RGB in [0, 1] (normalised by the model's
    transform), for ``rgbd`` depth clipped to [0, DEPTH_MAX_M] m and scaled to [0, 1], for
    ``rgbd-relief`` also the relief in [0, 1]."""
    if not rgb.flags.writeable:  # e.g. a view of a read-only buffer: torch wants a writable one
        rgb = np.array(rgb)
    x = torch.from_numpy(rgb).permute(2, 0, 1).to(torch.float32).div_(255.0)
    if input == "rgb":
        return x
    if depth is None:
        raise ValueError("an rgbd model needs the depth image")
    if not depth.flags.writeable:
        depth = np.array(depth)
    d = torch.from_numpy(depth).to(torch.float32).nan_to_num(0.0, 0.0, 0.0).clamp_(0.0, DEPTH_MAX_M).div_(DEPTH_MAX_M)
    if input == "rgbd":
        return torch.cat((x, d.unsqueeze(0)), dim=0)
    return torch.cat((x, d.unsqueeze(0), torch.from_numpy(relief(depth)).unsqueeze(0)), dim=0)


def state_dict_of(model: nn.Module) -> dict[str, torch.Tensor]:
    """A plain dict of detached CPU tensors (what the model file stores; ``weights_only``-safe)."""
    return {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}


__all__ = ["CONFIGS", "DEPTH_MAX_M", "IMAGE_SIZE", "INPUTS", "INPUT_CHANNELS", "FastBackbone", "YawRoIHeads", "build_model", "state_dict_of", "to_input"]
