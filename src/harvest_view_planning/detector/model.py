"""The fruit detector network, its training targets, its decoding and a ready-to-run wrapper.

FruitNet: a small fully convolutional one-stage detector (CenterNet-like). An RGB image of
``width x height`` (160x120 by default; any image is letterboxed to it) goes through four
stride-2 stages (16, 32, 64, 128 channels, two 3x3 conv + BN + ReLU each), a two-step top-down
path back to stride 4, and two heads at stride 4:

* ``heat`` (B, 1, H/4, W/4): logit of "a fruit's centre is in this cell"; its sigmoid is the
  confidence, trained towards the fruit's visible fraction (see :mod:`.data`);
* ``reg`` (B, 4, H/4, W/4): sub-cell offset of the centre (dx, dy in cells) and log box size
  (log w, log h in cells), read at the centre cell only.

Decoding: 3x3 max-pool peaks of the heatmap above ``min_score``, top ``max_detections``, boxes
from the regression there, greedy NMS at IoU 0.5, then back to the image's pixels.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..errors import ConfigError
from ..common.torchfiles import load_weights_only, refusal
from .boxes import Detection, DetectorError, Letterbox, nms

CLASS_NAME = "fruit"


@dataclass
class DetectorConfig:
    width: int = 160  # network input, pixels
    height: int = 120
    channels: tuple[int, ...] = (16, 32, 64, 128)  # per stride-2 stage
    head_channels: int = 32
    stride: int = 4  # output stride of the heads

    def __post_init__(self):
        self.channels = tuple(int(c) for c in self.channels)
        if len(self.channels) != 4 or min(self.channels) < 4:
            raise ConfigError(f"channels needs four stage widths >= 4, got {self.channels}")
        if self.stride != 4:
            raise ConfigError(f"only stride 4 is implemented, got {self.stride}")
        if self.width % 16 or self.height % 8 or self.width < 32 or self.height < 32:
            raise ConfigError(f"input size must be >= 32 with width a multiple of 16 and height of 8, "
                              f"got {self.width}x{self.height}")

    @property
    def out_size(self) -> tuple[int, int]:
        """(H, W) of the heads."""
        return self.height // self.stride, self.width // self.stride


def _block(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, 1, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class FruitNet(nn.Module):
    def __init__(self, config: DetectorConfig | None = None):
        super().__init__()
        self.config = config = config or DetectorConfig()
        c1, c2, c3, c4 = config.channels
        hc = config.head_channels
        self.s2, self.s4, self.s8, self.s16 = _block(3, c1, 2), _block(c1, c2, 2), _block(c2, c3, 2), _block(c3, c4, 2)
        self.lat8 = nn.Conv2d(c3, c4, 1)
        self.fuse8 = nn.Sequential(nn.Conv2d(c4, hc, 3, 1, 1, bias=False), nn.BatchNorm2d(hc), nn.ReLU(inplace=True))
        self.lat4 = nn.Conv2d(c2, hc, 1)
        self.fuse4 = nn.Sequential(nn.Conv2d(hc, hc, 3, 1, 1, bias=False), nn.BatchNorm2d(hc), nn.ReLU(inplace=True))
        self.heat = nn.Sequential(nn.Conv2d(hc, hc, 3, 1, 1), nn.ReLU(inplace=True), nn.Conv2d(hc, 1, 1))
        self.reg = nn.Sequential(nn.Conv2d(hc, hc, 3, 1, 1), nn.ReLU(inplace=True), nn.Conv2d(hc, 4, 1))
        nn.init.constant_(self.heat[-1].bias, -4.6)  # start at ~1 % confidence everywhere (focal-loss prior)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, 3, H, W) in [-0.5, 0.5] -> heat logits (B, 1, H/4, W/4), reg (B, 4, H/4, W/4)."""
        f4 = self.s4(self.s2(x))  # (B, c2, H/4, W/4)
        f8 = self.s8(f4)  # (B, c3, H/8, W/8)
        f16 = self.s16(f8)  # (B, c4, H/16, W/16)
        p8 = self.fuse8(self.lat8(f8) + F.interpolate(f16, size=f8.shape[-2:], mode="nearest"))  # (B, hc, H/8, W/8)
        p4 = self.fuse4(self.lat4(f4) + F.interpolate(p8, size=f4.shape[-2:], mode="nearest"))  # (B, hc, H/4, W/4)
        return self.heat(p4), self.reg(p4)


def images_to_tensor(images: np.ndarray) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float in [-0.5, 0.5]."""
    return torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float().div_(255.0).sub_(0.5)


# --------------------------------------------------------------------------- targets
def encode_targets(boxes: np.ndarray, quality: np.ndarray, config: DetectorConfig):
    """Training targets of one image.

    Args:
        boxes: (K, 4) in input pixels; quality: (K,) in [0, 1].
    Returns:
        heat (1, h, w) float32: per object a Gaussian (sigma = box size / 6 per axis, at least
        0.8 cells) scaled by its quality and peaking at its centre cell, max over objects;
        reg (4, h, w) float32 and mask (h, w) float32: dx, dy, log w, log h at centre cells.
    """
    h, w = config.out_size
    s = config.stride
    heat = np.zeros((1, h, w), np.float32)
    reg = np.zeros((4, h, w), np.float32)
    mask = np.zeros((h, w), np.float32)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    # Larger boxes first, so that a small fruit's centre cell keeps its own box when they share one.
    order = np.argsort(-(boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])) if len(boxes) else []
    for k in order:
        x0, y0, x1, y1 = boxes[k] / s
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        bw, bh = max(x1 - x0, 1e-3), max(y1 - y0, 1e-3)
        ix, iy = min(int(cx), w - 1), min(int(cy), h - 1)
        sx, sy = max(0.8, bw / 6), max(0.8, bh / 6)
        g = np.exp(-((xs - ix) ** 2 / (2 * sx * sx) + (ys - iy) ** 2 / (2 * sy * sy))) * float(quality[k])
        np.maximum(heat[0], g, out=heat[0])
        reg[:, iy, ix] = (cx - ix, cy - iy, np.log(bw), np.log(bh))
        mask[iy, ix] = 1.0
    return heat, reg, mask


def detection_loss(heat_logit: torch.Tensor, reg: torch.Tensor, heat_t: torch.Tensor, reg_t: torch.Tensor,
                   mask: torch.Tensor, reg_weight: float = 1.0) -> tuple[torch.Tensor, dict[str, float]]:
    """Quality focal loss on the heatmap plus L1 on the regression at centre cells.

    Shapes: heat (B, 1, h, w), reg (B, 4, h, w), mask (B, h, w). Both terms are normalised by the
    number of objects in the batch."""
    n = mask.sum().clamp(min=1.0)
    p = torch.sigmoid(heat_logit)
    qfl = F.binary_cross_entropy_with_logits(heat_logit, heat_t, reduction="none") * (p - heat_t).abs().pow(2)
    l_heat = qfl.sum() / n
    l_reg = (F.l1_loss(reg, reg_t, reduction="none").sum(1) * mask).sum() / n
    loss = l_heat + reg_weight * l_reg
    return loss, {"loss": float(loss.detach()), "heat": float(l_heat.detach()), "reg": float(l_reg.detach())}


# --------------------------------------------------------------------------- decoding
def decode(heat_logit: torch.Tensor, reg: torch.Tensor, config: DetectorConfig, min_score: float = 0.1,
           max_detections: int = 20, nms_iou: float = 0.5) -> list[tuple[np.ndarray, np.ndarray]]:
    """Network outputs -> per image (boxes (K, 4) in input pixels, scores (K,)), best first."""
    s = config.stride
    p = torch.sigmoid(heat_logit)  # (B, 1, h, w)
    peaks = p * (F.max_pool2d(p, 3, 1, 1) == p)
    out = []
    b, _, h, w = p.shape
    flat = peaks.reshape(b, -1)
    k = min(max_detections, flat.shape[1])
    scores, idx = flat.topk(k, dim=1)
    for i in range(b):
        keep = scores[i] >= min_score
        sc, ix = scores[i][keep].numpy(), idx[i][keep].numpy()
        ys, xs = ix // w, ix % w
        r = reg[i][:, ys, xs].numpy()  # (4, K)
        cx, cy = (xs + r[0]) * s, (ys + r[1]) * s
        bw, bh = np.exp(np.clip(r[2], -3, 6)) * s, np.exp(np.clip(r[3], -3, 6)) * s
        boxes = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], axis=1).reshape(-1, 4)
        boxes = np.clip(boxes, 0, [config.width, config.height, config.width, config.height])
        kept = nms(boxes, sc, nms_iou) if len(sc) else np.zeros(0, int)
        out.append((boxes[kept], sc[kept]))
    return out


# --------------------------------------------------------------------------- checkpoint
FORMAT = "hvp-fruit-detector-1"


def save_detector(path: str | Path, model: FruitNet, extra: dict | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cfg = asdict(model.config)
    cfg["channels"] = list(cfg["channels"])
    torch.save({"format": FORMAT, "config": cfg, "state_dict": model.state_dict(), "extra": extra or {}}, path)
    return path


def load_detector(path: str | Path) -> "Detector":
    from .shipped import HOW_TO_TRAIN
    path = Path(path)
    if not path.is_file():
        raise DetectorError(f"no detector model at {path}; train one with: {HOW_TO_TRAIN}")
    try:
        ckpt = load_weights_only(path)
    except Exception as err:  # torch raises several types for a file that is not a checkpoint
        # never torch's own text: it advises weights_only=False, which runs a malicious file's code
        raise DetectorError(f"{path} is not a detector model this package wrote: {refusal(err)}; "
                            f"train one with: {HOW_TO_TRAIN}") from err
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise DetectorError(f"{path} is not a detector model (format {ckpt.get('format') if isinstance(ckpt, dict) else '?'!r}, "
                            f"expected {FORMAT!r}); train one with: {HOW_TO_TRAIN}")
    try:
        model = FruitNet(DetectorConfig(**ckpt["config"]))
        model.load_state_dict(ckpt["state_dict"])
    except (RuntimeError, TypeError, KeyError, ConfigError) as err:
        raise DetectorError(f"{path}: the weights do not fit the network ({err})") from err
    return Detector(model, extra=ckpt.get("extra", {}), path=path)


def open_detector(model: str | Path | None = None, yolo: bool = False, yolo_imgsz: int = 320,
                  yolo_classes: tuple[str, ...] | None = None):
    """The detector to run: the package's own (``model``, or the shipped one), or with ``yolo``
    an Ultralytics YOLO weights file of the user's (the optional extra; see :mod:`.yolo`).
    Raises DetectorError saying how to get one."""
    if yolo:
        if not model:
            raise DetectorError("a YOLO detector needs its weights file (detector_node ~model, hvp detect "
                                "confidence --model); the shipped detector is not a YOLO")
        from .yolo import YoloDetector
        return YoloDetector(model, imgsz=yolo_imgsz, classes=yolo_classes)
    from .shipped import shipped_detector
    return load_detector(model or shipped_detector())


class Detector:
    """The network in eval mode behind one call: ``detect(rgb) -> [Detection]``."""

    def __init__(self, model: FruitNet, extra: dict | None = None, path: Path | None = None):
        self.model = model.eval()
        self.config = model.config
        self.extra = extra or {}
        self.path = path

    def detect(self, rgb: np.ndarray, min_score: float = 0.1, max_detections: int = 20) -> list[Detection]:
        """Fruits in an (H, W, 3) uint8 RGB image of any size; boxes in its pixels, best first."""
        return self.detect_batch([rgb], min_score, max_detections)[0]

    def detect_batch(self, images: list[np.ndarray], min_score: float = 0.1,
                     max_detections: int = 20) -> list[list[Detection]]:
        cfg = self.config
        inputs, boxes_back = [], []
        for rgb in images:
            rgb = np.asarray(rgb)
            if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
                raise DetectorError(f"expected an (H, W, 3) uint8 RGB image, got {rgb.dtype} {rgb.shape}")
            lb = Letterbox.fit(rgb.shape[1], rgb.shape[0], cfg.width, cfg.height)
            inputs.append(lb.apply(rgb))
            boxes_back.append(lb)
        with torch.no_grad():
            heat, reg = self.model(images_to_tensor(np.stack(inputs)))
        out = []
        for (boxes, scores), lb, rgb in zip(decode(heat, reg, cfg, min_score, max_detections), boxes_back, images):
            h, w = rgb.shape[:2]
            img_boxes = np.clip(lb.to_image(boxes), 0, [w, h, w, h])
            out.append([Detection(CLASS_NAME, float(s), b) for b, s in zip(img_boxes, scores)])
        return out

    @property
    def n_parameters(self) -> int:
        return sum(p.numel() for p in self.model.parameters())
