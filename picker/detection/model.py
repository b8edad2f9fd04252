"""The block detector's network: torchvision Faster R-CNN on a slim MobileNetV3-small FPN.

Built without pretrained weights (nothing is downloaded). Sized for blocks seen from the
arm: at the 320x240 input, the synthetic boxes measure ~30-160 px a side (median ~65; 5 %
under 45 px), so the FPN takes the stride-16 and stride-32 stages (plus a stride-64 pool
level) with anchors of 32-48, 64-96 and 128-192 px, and the box head is 256 wide on
128-channel 7x7 RoI features. The image the network sees is exactly ``input_size``: callers
resize frames to it first (see :class:`picker.detection.detector.Detector`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import torch
from torch import nn
from torchvision.models import mobilenet_v3_small
from torchvision.models.detection import FasterRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.ops import MultiScaleRoIAlign
from torchvision.ops.feature_pyramid_network import LastLevelMaxPool

BN_MOMENTUM = 0.1


@dataclass(frozen=True)
class ModelConfig:
    """Everything that fixes the network's shape; stored in the model card.

    Attributes:
        classes: class names; network label k + 1 is ``classes[k]`` (0 is background).
        input_size: (w, h) px of the image the network is given.
        fpn_channels: FPN width.
        box_head: width of the two-layer box head.
        anchor_sizes: per FPN level (stride 16, 32, 64), px.
        aspect_ratios: h / w of the anchors, the same at every level.
    """

    classes: tuple[str, ...]
    input_size: tuple[int, int] = (320, 240)
    fpn_channels: int = 128
    box_head: int = 256
    anchor_sizes: tuple[tuple[int, ...], ...] = ((32, 48), (64, 96), (128, 192))
    aspect_ratios: tuple[float, ...] = (0.5, 1.0, 2.0)
    rpn_pre_nms_test: int = 150
    rpn_post_nms_test: int = 100
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["classes"] = list(self.classes)
        d["input_size"] = list(self.input_size)
        d["anchor_sizes"] = [list(a) for a in self.anchor_sizes]
        d["aspect_ratios"] = list(self.aspect_ratios)
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> ModelConfig:
        """The config stored in a weights file.

        Raises:
            ValueError: classes that are not a list of names, or an input size that is not
                two positive integers (KeyError / TypeError for missing or odd fields).
        """
        classes, size = d["classes"], d["input_size"]
        if not isinstance(classes, list | tuple) or not all(isinstance(c, str) for c in classes):
            raise ValueError(f"classes: expected a list of names, got {classes!r}")
        if len(size) != 2 or not all(int(v) == v and v > 0 for v in size):
            raise ValueError(f"input_size: expected two positive integers, got {size!r}")
        return ModelConfig(
            classes=tuple(d["classes"]),
            input_size=(int(d["input_size"][0]), int(d["input_size"][1])),
            fpn_channels=int(d.get("fpn_channels", 128)),
            box_head=int(d.get("box_head", 256)),
            anchor_sizes=tuple(tuple(int(s) for s in a) for a in d["anchor_sizes"]),
            aspect_ratios=tuple(float(a) for a in d["aspect_ratios"]),
            rpn_pre_nms_test=int(d.get("rpn_pre_nms_test", 150)),
            rpn_post_nms_test=int(d.get("rpn_post_nms_test", 100)),
            extra=dict(d.get("extra", {})),
        )


def _backbone(fpn_channels: int) -> BackboneWithFPN:
    """MobileNetV3-small features (BatchNorm, trained from scratch) with a 2-level FPN.

    Stages: features[8] is the last stride-16 block (48 ch), features[12] the final 1x1
    conv at stride 32 (576 ch).
    """
    features = mobilenet_v3_small(weights=None).features
    return BackboneWithFPN(
        features,
        return_layers={"8": "0", "12": "1"},
        in_channels_list=[48, 576],
        out_channels=fpn_channels,
        extra_blocks=LastLevelMaxPool(),
    )


def build_model(cfg: ModelConfig) -> FasterRCNN:
    """The untrained detector for ``cfg`` (random init, deterministic under torch.manual_seed).

    Input: a list of float tensors 3 x H x W in [0, 1], RGB, H x W = input_size[::-1].
    Output in eval mode: per image ``boxes`` (N x 4 px), ``labels`` (N, 1-based), ``scores``.
    """
    w, h = cfg.input_size
    anchors = AnchorGenerator(
        sizes=cfg.anchor_sizes, aspect_ratios=(cfg.aspect_ratios,) * len(cfg.anchor_sizes)
    )
    roi = MultiScaleRoIAlign(featmap_names=["0", "1"], output_size=7, sampling_ratio=2)
    head = TwoMLPHead(cfg.fpn_channels * 7 * 7, cfg.box_head)
    model = FasterRCNN(
        _backbone(cfg.fpn_channels),
        num_classes=None,
        min_size=min(w, h),
        max_size=max(w, h),
        image_mean=[0.485, 0.456, 0.406],
        image_std=[0.229, 0.224, 0.225],
        rpn_anchor_generator=anchors,
        rpn_pre_nms_top_n_train=600,
        rpn_post_nms_top_n_train=300,
        rpn_pre_nms_top_n_test=cfg.rpn_pre_nms_test,
        rpn_post_nms_top_n_test=cfg.rpn_post_nms_test,
        rpn_batch_size_per_image=128,
        box_roi_pool=roi,
        box_head=head,
        box_predictor=FastRCNNPredictor(cfg.box_head, len(cfg.classes) + 1),
        box_batch_size_per_image=128,
        box_score_thresh=0.01,
        box_detections_per_img=50,
    )
    # torchvision's MobileNetV3 tracks BatchNorm statistics with momentum 0.01, sized for
    # fine-tuning; from scratch the weights move faster than that average follows.
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.momentum = BN_MOMENTUM
    return model


@torch.no_grad()
def recalibrate_batchnorm(model: FasterRCNN, images: list[torch.Tensor], batch: int = 8) -> None:
    """Re-estimate every BatchNorm's running mean and variance on ``images`` (exact average).

    Evaluation uses the running statistics; their exponential average lags a network that
    is still learning fast, so they are recomputed before each validation and save.

    Args:
        model: the detector (its mode is restored afterwards).
        images: network inputs, 3 x H x W RGB float in [0, 1].
        batch: images per forward pass.
    """
    bns = [m for m in model.modules() if isinstance(m, nn.BatchNorm2d)]
    was_training = model.training
    for m in bns:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
    model.backbone.train()
    device = next(model.parameters()).device
    for i in range(0, len(images), batch):
        x = torch.stack(images[i : i + batch]).to(device)
        model.backbone(model.transform.normalize(x))
    for m in bns:
        m.momentum = BN_MOMENTUM
    model.train(was_training)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
