"""The ACT network: a conditional VAE over action chunks (Zhao et al. 2023; Li & Kasaei).

* CVAE encoder (training only): a transformer encoder over ``[CLS, Δp, a_1 .. a_k]`` with fixed
  1-D sine positions; the CLS output gives the mean and log-variance of the style variable z.
* Decoder: a ResNet-18 layout (torchvision ``BasicBlock``, layers [2, 2, 2, 2], configurable base
  width, 4-channel RGB-D stem, trained from scratch) -> 1x1 conv to ``hidden_dim`` tokens with 2-D
  sine positions; a transformer encoder over ``[z, Δp, image tokens]``; a transformer decoder
  whose k learned queries pass through *every* decoder layer (the original ACT code returned
  only the first layer's output); an MLP head giving k actions.

Positions are added to queries and keys in every attention layer, as in DETR/ACT. Inputs and
outputs here are normalised (see :class:`~harvest_view_planning.act.policy.ACTPolicy`).
Training and inference are separate methods: :meth:`ACT.forward_train` needs the action chunk
and its padding mask, :meth:`ACT.forward_inference` uses z = 0.
"""
from __future__ import annotations

import math

import torch
from torch import Tensor, nn
from torchvision.models.resnet import BasicBlock

from .config import ACTION_DIM, STATE_DIM, ACTConfig


# --------------------------------------------------------------------------- positions
def sine_positions_1d(n: int, dim: int) -> Tensor:
    """(n, dim) fixed sine/cosine table (Vaswani et al.)."""
    pos = torch.arange(n, dtype=torch.float32)[:, None]  # (n, 1)
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))  # (dim/2,)
    table = torch.zeros(n, dim)
    table[:, 0::2] = torch.sin(pos * freq)
    table[:, 1::2] = torch.cos(pos * freq)[:, : dim // 2]
    return table


def sine_positions_2d(height: int, width: int, dim: int, temperature: float = 10000.0) -> Tensor:
    """(height * width, dim) DETR-style 2-D sine positions (normalised to [0, 2 pi]); the first
    half of the channels encodes y, the second x. Row-major, as ``flatten(2)`` orders tokens."""
    half = dim // 2
    y = torch.arange(1, height + 1, dtype=torch.float32) / (height + 1e-6) * 2 * math.pi  # (h,)
    x = torch.arange(1, width + 1, dtype=torch.float32) / (width + 1e-6) * 2 * math.pi  # (w,)
    dim_t = temperature ** (2 * (torch.arange(half, dtype=torch.float32) // 2) / half)  # (half,)
    py = y[:, None] / dim_t  # (h, half)
    px = x[:, None] / dim_t  # (w, half)
    py = torch.stack([py[:, 0::2].sin(), py[:, 1::2].cos()], dim=2).flatten(1)  # (h, half)
    px = torch.stack([px[:, 0::2].sin(), px[:, 1::2].cos()], dim=2).flatten(1)  # (w, half)
    pos = torch.cat([py[:, None, :].expand(height, width, half), px[None, :, :].expand(height, width, half)], dim=2)
    return pos.reshape(height * width, dim)  # (h*w, dim)


# --------------------------------------------------------------------------- backbone
def feature_map_size(height: int, width: int, stride: int = 32) -> tuple[int, int]:
    """(h, w) of :class:`ResNetBackbone`'s output (total ``stride`` 32 or 16) for an input of
    ``height`` x ``width``."""
    def down(n: int, k: int, s: int, p: int) -> int:
        return (n + 2 * p - k) // s + 1
    out = []
    for n in (height, width):
        n = down(down(n, 7, 2, 3), 3, 2, 1)  # stem conv, max pool
        for _ in range(3 if stride == 32 else 2):  # layer2..4 (layer4 keeps the size at 16), 3x3 stride 2
            n = down(n, 3, 2, 1)  # (the 1x1 shortcut gives the same size)
        out.append(n)
    return out[0], out[1]


class ResNetBackbone(nn.Module):
    """ResNet-18 layout (BasicBlock x [2, 2, 2, 2], widths w, 2w, 4w, 8w), stride 32, no pooling
    head. ``width=64`` is torchvision's resnet18 trunk. ``stride=16``: layer4 keeps its input's
    size, so the map has four times the cells (6 x 8 instead of 3 x 4 for 96 x 128 images)."""

    def __init__(self, in_channels: int = 4, width: int = 16, stride: int = 32):
        if stride not in (16, 32):
            raise ValueError(f"backbone stride must be 16 or 32, got {stride!r}")
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, width, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self._inplanes = width
        self.layer1 = self._make_layer(width, 2, stride=1)
        self.layer2 = self._make_layer(2 * width, 2, stride=2)
        self.layer3 = self._make_layer(4 * width, 2, stride=2)
        self.layer4 = self._make_layer(8 * width, 2, stride=2 if stride == 32 else 1)
        self.out_channels = 8 * width
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        # Each residual branch starts as zero, so every block starts as the identity: trains
        # well from scratch (Goyal et al. 2017, torchvision's zero_init_residual).
        for m in self.modules():
            if isinstance(m, BasicBlock):
                nn.init.zeros_(m.bn2.weight)

    def _make_layer(self, planes: int, blocks: int, stride: int) -> nn.Sequential:
        downsample = None
        if stride != 1 or self._inplanes != planes:
            downsample = nn.Sequential(nn.Conv2d(self._inplanes, planes, 1, stride=stride, bias=False),
                                       nn.BatchNorm2d(planes))
        layers = [BasicBlock(self._inplanes, planes, stride, downsample)]
        self._inplanes = planes
        layers += [BasicBlock(planes, planes) for _ in range(blocks - 1)]
        return nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:  # (B, C, H, W) -> (B, 8w, H/32, W/32)
        return self.forward_maps(x)[0]

    def forward_maps(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """layer4's map (what :meth:`forward` returns) and layer3's (B, 4w, H/16, W/16)."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        f3 = self.layer3(self.layer2(self.layer1(x)))
        return self.layer4(f3), f3


# --------------------------------------------------------------------------- transformer
class _FeedForward(nn.Module):
    def __init__(self, dim: int, ff_dim: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(dim, ff_dim), nn.ReLU(inplace=True), nn.Dropout(dropout),
                                 nn.Linear(ff_dim, dim))

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


class EncoderLayer(nn.Module):
    """Self-attention + feed-forward; ``pos`` is added to queries and keys (not values)."""

    def __init__(self, dim: int, n_heads: int, ff_dim: int, dropout: float, pre_norm: bool):
        super().__init__()
        self.attn = nn.MultiheadAttention(dim, n_heads, dropout=dropout, batch_first=True)
        self.ff = _FeedForward(dim, ff_dim, dropout)
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.drop1, self.drop2 = nn.Dropout(dropout), nn.Dropout(dropout)
        self.pre_norm = pre_norm

    def forward(self, x: Tensor, pos: Tensor, key_padding_mask: Tensor | None = None) -> Tensor:
        # x, pos: (B, S, D); key_padding_mask: (B, S) True = ignore
        if self.pre_norm:
            h = self.norm1(x)
            q = h + pos
            x = x + self.drop1(self.attn(q, q, h, key_padding_mask=key_padding_mask, need_weights=False)[0])
            return x + self.drop2(self.ff(self.norm2(x)))
        q = x + pos
        x = self.norm1(x + self.drop1(self.attn(q, q, x, key_padding_mask=key_padding_mask, need_weights=False)[0]))
        return self.norm2(x + self.drop2(self.ff(x)))


class DecoderLayer(nn.Module):
    """Self-attention over the queries, cross-attention to the encoder memory, feed-forward."""

    def __init__(self, dim: int, n_heads: int, ff_dim: int, dropout: float, pre_norm: bool):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(dim, n_heads, dropout=dropout, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(dim, n_heads, dropout=dropout, batch_first=True)
        self.ff = _FeedForward(dim, ff_dim, dropout)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(dim), nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.drop1, self.drop2, self.drop3 = nn.Dropout(dropout), nn.Dropout(dropout), nn.Dropout(dropout)
        self.pre_norm = pre_norm

    def forward(self, x: Tensor, query_pos: Tensor, memory: Tensor, memory_pos: Tensor) -> Tensor:
        # x, query_pos: (B, k, D); memory, memory_pos: (B, S, D)
        mem_k = memory + memory_pos
        if self.pre_norm:
            h = self.norm1(x)
            q = h + query_pos
            x = x + self.drop1(self.self_attn(q, q, h, need_weights=False)[0])
            h = self.norm2(x)
            x = x + self.drop2(self.cross_attn(h + query_pos, mem_k, memory, need_weights=False)[0])
            return x + self.drop3(self.ff(self.norm3(x)))
        q = x + query_pos
        x = self.norm1(x + self.drop1(self.self_attn(q, q, x, need_weights=False)[0]))
        x = self.norm2(x + self.drop2(self.cross_attn(x + query_pos, mem_k, memory, need_weights=False)[0]))
        return self.norm3(x + self.drop3(self.ff(x)))


class Encoder(nn.Module):
    def __init__(self, n_layers: int, dim: int, n_heads: int, ff_dim: int, dropout: float, pre_norm: bool):
        super().__init__()
        self.layers = nn.ModuleList(EncoderLayer(dim, n_heads, ff_dim, dropout, pre_norm) for _ in range(n_layers))
        self.norm = nn.LayerNorm(dim) if pre_norm else nn.Identity()

    def forward(self, x: Tensor, pos: Tensor, key_padding_mask: Tensor | None = None) -> Tensor:
        for layer in self.layers:
            x = layer(x, pos, key_padding_mask)
        return self.norm(x)


class Decoder(nn.Module):
    def __init__(self, n_layers: int, dim: int, n_heads: int, ff_dim: int, dropout: float, pre_norm: bool):
        super().__init__()
        self.layers = nn.ModuleList(DecoderLayer(dim, n_heads, ff_dim, dropout, pre_norm) for _ in range(n_layers))
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: Tensor, query_pos: Tensor, memory: Tensor, memory_pos: Tensor) -> Tensor:
        for layer in self.layers:  # every layer, in order
            x = layer(x, query_pos, memory, memory_pos)
        return self.norm(x)


# --------------------------------------------------------------------------- the CVAE
class OwnDoneHead(nn.Module):
    """P(ideal view) from a backbone of its own (the motion's layout, its grid cell by cell):
    features learnt for the stop alone, where the other inputs reuse what the motion learnt."""

    def __init__(self, config: ACTConfig, features: int):
        super().__init__()
        self.backbone = ResNetBackbone(config.image_channels, config.backbone_width, config.backbone_stride)
        self.mlp = nn.Sequential(nn.Linear(features, config.hidden_dim), nn.ReLU(inplace=True),
                                 nn.Linear(config.hidden_dim, 1))

    def forward(self, image: Tensor) -> Tensor:  # (B, 4, H, W) -> (B, 1) logit
        return self.mlp(self.backbone(image).flatten(1))


class ACT(nn.Module):
    """The ACT CVAE. All tensors are normalised (Δp and actions by the dataset statistics,
    images in [0, 1]); the policy wrapper does the conversions."""

    def __init__(self, config: ACTConfig):
        super().__init__()
        self.config = config
        c = config
        d = c.hidden_dim
        layer_args = (d, c.n_heads, c.feedforward_dim, c.dropout, c.pre_norm)
        # CVAE encoder (training only)
        self.vae_cls = nn.Parameter(torch.zeros(1, 1, d))
        self.vae_state_proj = nn.Linear(STATE_DIM, d)
        self.vae_action_proj = nn.Linear(ACTION_DIM, d)
        self.vae_encoder = Encoder(c.n_vae_encoder_layers, *layer_args)
        self.vae_latent_proj = nn.Linear(d, 2 * c.latent_dim)
        self.register_buffer("vae_pos", sine_positions_1d(c.chunk_size + 2, d)[None], persistent=False)  # (1, k+2, D)
        # Decoder
        self.backbone = ResNetBackbone(c.input_channels, c.backbone_width, c.backbone_stride)
        self.image_proj = nn.Conv2d(self.backbone.out_channels, d, kernel_size=1)
        self.state_proj = nn.Linear(STATE_DIM, d)
        self.latent_proj = nn.Linear(c.latent_dim, d)
        self.token_pos = nn.Parameter(torch.zeros(1, 2, d))  # learned positions of the z and Δp tokens
        self.encoder = Encoder(c.n_encoder_layers, *layer_args)
        self.query_pos = nn.Parameter(torch.zeros(1, c.chunk_size, d))  # the k learned queries
        self.decoder = Decoder(c.n_decoder_layers, *layer_args)
        self.head = nn.Sequential(nn.Linear(d, d), nn.ReLU(inplace=True), nn.Linear(d, ACTION_DIM))
        # P(ideal view) from the image features only (no z, no Δp): what the image shows, pooled
        # over the map or cell by cell (done_head_input)
        self.feature_size = feature_map_size(c.image_height, c.image_width, c.backbone_stride)
        done_in = self.backbone.out_channels * (1 if c.done_head_input == "pool" else
                                                self.feature_size[0] * self.feature_size[1])
        if c.done_head_input == "grid+layer3":  # and layer3's finer map (stride 16), cell by cell
            h3, w3 = feature_map_size(c.image_height, c.image_width, 16)
            done_in += self.backbone.out_channels // 2 * h3 * w3
        def image_head() -> nn.Module:  # one logit from the image features
            return nn.Sequential(nn.Linear(done_in, d), nn.ReLU(inplace=True), nn.Linear(d, 1))
        if c.done_head and c.done_head_input == "own":  # its own backbone, trained for the stop alone
            self.done_head = OwnDoneHead(c, done_in)
        else:
            self.done_head = image_head() if c.done_head else None
        # The target's visible fraction from the same features (training only: an auxiliary loss)
        self.visible_head = image_head() if c.visible_weight > 0 else None
        # Where the target is (image position, distance: episodes/targets.py) from the encoder's
        # output tokens, the decoder's memory (training only: an auxiliary loss)
        n_memory = 2 + self.feature_size[0] * self.feature_size[1]
        self.target_head = (nn.Sequential(nn.Linear(n_memory * d, d), nn.ReLU(inplace=True), nn.Linear(d, 3))
                            if c.target_weight > 0 else None)
        # A buffer, not a cache filled lazily: a tensor first made under inference_mode could
        # not be used for training afterwards.
        self.register_buffer("image_pos", sine_positions_2d(*self.feature_size, d)[None], persistent=False)  # (1, h*w, D)
        self._init_transformer()

    def _init_transformer(self) -> None:
        for name, p in self.named_parameters():
            if name.startswith("backbone.") or name.startswith("done_head.backbone."):
                continue  # kaiming, set by ResNetBackbone
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)
        for p in (self.vae_cls, self.token_pos, self.query_pos):
            nn.init.normal_(p, std=0.02)
        # Start the posterior near the prior (KL ~ 0 instead of ~30 with xavier), so that the
        # beta-weighted KL does not swamp the reconstruction loss in the first steps.
        nn.init.normal_(self.vae_latent_proj.weight, std=0.01)
        nn.init.zeros_(self.vae_latent_proj.bias)

    @property
    def backbone_parameters(self) -> list[nn.Parameter]:
        return list(self.backbone.parameters())

    @property
    def other_parameters(self) -> list[nn.Parameter]:
        ids = {id(p) for p in self.backbone.parameters()}
        return [p for p in self.parameters() if id(p) not in ids]

    def _image_pos(self, h: int, w: int, ref: Tensor) -> Tensor:
        if self.image_pos.shape[1] == h * w and (h, w) == self.feature_size:
            return self.image_pos  # (1, h*w, D)
        # Another input size than the config's (the policy resizes, so only direct callers)
        return sine_positions_2d(h, w, self.config.hidden_dim).to(device=ref.device, dtype=ref.dtype)[None]

    # ------------------------------------------------------------------ CVAE encoder
    def encode_latent(self, delta_pose: Tensor, actions: Tensor, is_pad: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior q(z | Δp, a_{t:t+k}).

        Args:
            delta_pose: (B, 6) normalised.
            actions: (B, k, 6) normalised.
            is_pad: (B, k) bool, True past the episode end (those tokens are not attended to).
        Returns:
            mu, logvar: (B, latent_dim) each.
        """
        b = delta_pose.shape[0]
        tokens = torch.cat([self.vae_cls.expand(b, -1, -1),  # (B, 1, D)
                            self.vae_state_proj(delta_pose)[:, None],  # (B, 1, D)
                            self.vae_action_proj(actions)], dim=1)  # (B, k+2, D)
        keep = torch.zeros(b, 2, dtype=torch.bool, device=is_pad.device)
        mask = torch.cat([keep, is_pad.bool()], dim=1)  # (B, k+2)
        out = self.vae_encoder(tokens, self.vae_pos.expand(b, -1, -1), key_padding_mask=mask)  # (B, k+2, D)
        stats = self.vae_latent_proj(out[:, 0])  # (B, 2 * latent)
        mu, logvar = stats.chunk(2, dim=1)  # (B, latent) each
        return mu, logvar

    # ------------------------------------------------------------------ decoder
    def decode(self, image: Tensor, delta_pose: Tensor, z: Tensor) -> Tensor:
        """Action chunk from an observation and a style variable.

        Args:
            image: (B, 4, H, W) in [0, 1].
            delta_pose: (B, 6) normalised.
            z: (B, latent_dim).
        Returns:
            (B, k, 6) normalised actions.
        """
        return self.decode_with_done(image, delta_pose, z)[0]

    def decode_with_done(self, image: Tensor, delta_pose: Tensor, z: Tensor) -> tuple[Tensor, Tensor | None]:
        """:meth:`decode` plus the done head's logit (B,), or None without a done head."""
        return self.decode_heads(image, delta_pose, z, visible=False)[:2]

    def decode_heads(self, image: Tensor, delta_pose: Tensor, z: Tensor,
                     visible: bool = True) -> tuple[Tensor, Tensor | None, Tensor | None]:
        """:meth:`decode_with_done` plus the visible-fraction head's logit (B,) (None without
        one, or with ``visible`` false)."""
        pred, done, seen, _ = self.decode_all(image, delta_pose, z, visible)
        return pred, done, seen

    def decode_all(self, image: Tensor, delta_pose: Tensor, z: Tensor, aux: bool = True
                   ) -> tuple[Tensor, Tensor | None, Tensor | None, Tensor | None]:
        """:meth:`decode_heads` plus the target head's (B, 3) (None without one, or with ``aux``
        false); ``aux`` false skips both training-only heads."""
        b = image.shape[0]
        # Plain NCHW: a channels-last view (e.g. an HWC array's transpose) sends small convs to
        # kernels that corrupted the heap in backward (torch 2.14.1 CPU, widths 4 and 8).
        image = image.contiguous()
        source = self.config.done_head_input
        fmap, f3 = self.backbone.forward_maps(image)  # (B, 8w, h, w), (B, 4w, 2h, 2w) at stride 32
        done = seen = None
        if source == "own" and self.done_head is not None:
            done = self.done_head(image)[:, 0]  # (B,)
        elif self.done_head is not None or (aux and self.visible_head is not None):
            pooled = fmap.mean(dim=(2, 3)) if source == "pool" else fmap.flatten(1)
            if source == "grid+layer3":
                pooled = torch.cat([pooled, f3.flatten(1)], dim=1)
            if self.done_head is not None:
                done = self.done_head(pooled)[:, 0]  # (B,)
            if aux and self.visible_head is not None:
                seen = self.visible_head(pooled)[:, 0]  # (B,)
        feat = self.image_proj(fmap)  # (B, D, h, w)
        h, w = feat.shape[-2:]
        img_tokens = feat.flatten(2).transpose(1, 2)  # (B, h*w, D)
        tokens = torch.cat([self.latent_proj(z)[:, None],  # (B, 1, D)
                            self.state_proj(delta_pose)[:, None],  # (B, 1, D)
                            img_tokens], dim=1)  # (B, 2 + h*w, D)
        pos = torch.cat([self.token_pos, self._image_pos(h, w, feat)], dim=1).expand(b, -1, -1)  # (B, 2 + h*w, D)
        memory = self.encoder(tokens, pos)  # (B, 2 + h*w, D)
        queries = self.query_pos.expand(b, -1, -1)  # (B, k, D)
        out = self.decoder(torch.zeros_like(queries), queries, memory, pos)  # (B, k, D)
        where = None
        if aux and self.target_head is not None and memory[0].numel() == self.target_head[0].in_features:
            where = self.target_head(memory.flatten(1))  # (B, 3); not at another input size than the config's
        return self.head(out), done, seen, where  # (B, k, 6), (B,) or None, (B,) or None, (B, 3) or None

    forward = decode  # nn.Module's call: explicit z, no mode switch

    def forward_train(self, image: Tensor, delta_pose: Tensor, actions: Tensor,
                      is_pad: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
        """Training pass: z sampled from the posterior (reparameterised).

        Returns:
            pred (B, k, 6), mu (B, latent_dim), logvar (B, latent_dim), done logit (B,) or None.
        """
        return self.forward_train_heads(image, delta_pose, actions, is_pad)[:4]

    def forward_train_heads(self, image: Tensor, delta_pose: Tensor, actions: Tensor,
                            is_pad: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor | None, Tensor | None]:
        """:meth:`forward_train` plus the visible-fraction logit (B,) or None."""
        return self.forward_train_all(image, delta_pose, actions, is_pad)[:5]

    def forward_train_all(self, image: Tensor, delta_pose: Tensor, actions: Tensor, is_pad: Tensor
                          ) -> tuple[Tensor, Tensor, Tensor, Tensor | None, Tensor | None, Tensor | None]:
        """:meth:`forward_train_heads` plus the target head's (B, 3) or None."""
        mu, logvar = self.encode_latent(delta_pose, actions, is_pad)
        z = mu + torch.exp(0.5 * logvar) * torch.randn_like(mu)  # (B, latent)
        pred, done, seen, where = self.decode_all(image, delta_pose, z)
        return pred, mu, logvar, done, seen, where

    def forward_inference(self, image: Tensor, delta_pose: Tensor) -> Tensor:
        """Inference pass: z = 0 (the prior's mean). Returns (B, k, 6)."""
        return self.forward_inference_with_done(image, delta_pose)[0]

    def forward_inference_with_done(self, image: Tensor, delta_pose: Tensor) -> tuple[Tensor, Tensor | None]:
        """Inference pass with the done head's logit: (B, k, 6), (B,) or None."""
        z = torch.zeros(image.shape[0], self.config.latent_dim, device=image.device, dtype=image.dtype)
        return self.decode_with_done(image, delta_pose, z)
