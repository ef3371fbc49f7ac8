"""ImagingNoise: the paper's Imaging Noise Generator (ING, Sec. 3.4) with ELD's noise model."""

from __future__ import annotations

import warnings

import torch

from .._checks import Interval, check_device
from ..cameras import ProfileTable, list_cameras, resolve_camera
from ..functional import isp as gamma_isp
from ..functional import noise as fn
from ..functional import unprocess as unprocessing
from ..params import check_record
from .base import RandomTransform
from .records import UNPROCESS_COLUMNS, ImagingNoiseParams
from .unprocessing import UnprocessParams
from .samplers import ImagingNoiseSampler
from .settings import ISP_MODELS, NOISE_COMPOSITIONS, ImagingNoiseConfig  # noqa: F401  (their old home)


class ImagingNoise(RandomTransform):
    """Night sensor noise: inverse ISP to a dark raw frame, shot + read noise, ISP back.

    Per sample (paper Sec. 3.4, defaults reproduce the paper)::

        R  = s_bit * I**(1/g_n) / s_n                      dark raw, DN (g_n = 1/2.2)
        R' = K * Poisson(R / K) + N_read [+ N_row] [then rounded]
        I' = clip(s_n * R' / s_bit, 0, 1) ** g_n

    with ``s_n ~ U(ratio_range)``, ``log K ~ U(log gain_range)``, a camera drawn uniformly from
    ``cameras`` and its read-noise parameters drawn from ELD's log-linear fits at ``K``.
    The digital gain ``s_n`` multiplies the whole noisy raw (ELD; see ``docs/noise.md`` for why not
    the paper's printed formula).

    Parameters
    ----------
    gain_range : (float, float)
        ``(K_min, K_max)``, DN per electron; paper: (0.1, 1).
    ratio_range : (float, float)
        ``s_n`` range; paper: (100, 300).
    cameras : str, NoiseProfile, or a sequence of them
        Camera profiles (built-in names, profiles, their dicts, or .json/.toml paths); one camera
        may be given alone. Default: ELD's five.
    noise : str
        Composition: ``"P"`` (shot), ``"N"`` (Gaussian read), ``"TL"`` (Tukey-lambda read),
        ``"P+N"`` or ``"P+TL"`` (default, the paper's).
    row : bool
        Add row noise (ELD); off in the paper.
    quantize : bool
        Round the noisy raw to integer DN (ELD); off in the paper.
    bit_depth : int
        Raw bit depth, an int in [1, 24]; ``s_bit = 2**bit_depth - 1``. The ELD calibrations are
        14-bit.
    isp : str
        ``"gamma"`` (the paper's gamma-only ISP) or ``"unprocess"`` (Brooks et al. 2019: tone
        curve, gamma, CCM, white balance, RGGB mosaic; noise is added per Bayer site).
    exact_poisson_below : float
        Electron count below which shot noise is exact Poisson (see ``functional.poisson``), in
        ``(0, 256]`` (``functional.noise.MAX_EXACT_POISSON_BELOW``).
    color_bias : bool
        Add ELD's per-K colour bias (the camera's mean dark offset per Bayer site, DN, from
        ``NoiseProfile.color_bias_dn``) to the noisy raw before quantisation; off in the paper.
        RGB raw gets R, the mean of the two G sites, and B (see ``docs/cameras.md``).
    rng_device : str, optional
        Deprecated and ignored (``DeprecationWarning``): the noise uniforms are counter-based,
        a pure function of ``params.noise_seed`` and the element index, so the same record gives
        the same noise on every device (to float rounding).

    On CPU the whole chain runs as one fused numba kernel (``functional.kernels.noise``); on
    CUDA, or where the kernels are unavailable, as torch ops with the same math and uniforms.

    The settings are declared in :class:`~daynight_aug.transforms.settings.ImagingNoiseConfig`
    (``self.settings``; each readable as an attribute), the draws made by
    :class:`~daynight_aug.transforms.samplers.ImagingNoiseSampler` (``self.sampler``).
    """

    config_type = ImagingNoiseConfig
    params_type = ImagingNoiseParams

    def __init__(
        self,
        gain_range=(0.1, 1.0),
        ratio_range=(100.0, 300.0),
        cameras=None,
        noise: str = "P+TL",
        row: bool = False,
        quantize: bool = False,
        bit_depth: int = 14,
        isp: str = "gamma",
        exact_poisson_below: float = fn.EXACT_POISSON_BELOW,
        rng_device: str | None = None,
        color_bias: bool = False,
    ):
        self.settings = ImagingNoiseConfig(
            gain_range=gain_range, ratio_range=ratio_range, noise=noise, row=row, quantize=quantize, bit_depth=bit_depth,
            isp=isp, exact_poisson_below=exact_poisson_below, color_bias=color_bias,
        )
        self.white_level = gamma_isp.white_level(self.bit_depth)
        profiles = _profiles(cameras)
        for p in profiles:
            if p.bit_depth != self.bit_depth:
                raise ValueError(
                    f"cameras: profile {p.name!r} is calibrated for {p.bit_depth}-bit raw, but bit_depth={self.bit_depth}"
                )
        self.profiles = ProfileTable(profiles)
        if rng_device is not None:
            check_device(rng_device, "rng_device")
            warnings.warn(
                "ImagingNoise: rng_device is deprecated and ignored; noise is counter-based and the "
                "same on every device",
                DeprecationWarning,
                stacklevel=2,
            )
        if self.color_bias:
            self.profiles.color_bias_table  # checks the profiles' colour-bias rows here, once
        self.sampler = ImagingNoiseSampler(self.settings, self.profiles)

    @property
    def cameras(self) -> tuple[str, ...]:
        """Names of the configured camera profiles, in ``camera_index`` order."""
        return tuple(p.name for p in self.profiles.profiles)

    def record_bounds(self) -> dict:
        """With ``color_bias``, ``camera_index`` within the cameras (their colour-bias table is indexed by it)."""
        return {"camera_index": Interval(0, len(self.profiles) - 1)} if self.color_bias else {}

    def check_params(self, params: ImagingNoiseParams, name: str = "params") -> None:
        """The base class's field checks (ratio and gain finite > 0, noise scales finite >= 0,
        the Tukey lambda in :data:`~daynight_aug.cameras.TUKEY_LAMBDA_RANGE`, noise seeds >= 0),
        and with ``isp="unprocess"`` the unprocessing parameters (:data:`UNPROCESS_COLUMNS`)."""
        super().check_params(params, name)
        if self.isp == "unprocess":
            if not isinstance(params.isp, UnprocessParams):
                raise TypeError(f"{name}.isp: expected unprocessing parameters (UnprocessParams) for isp='unprocess', got {type(params.isp).__name__}")
            check_record(params.isp, f"{name}.isp", UNPROCESS_COLUMNS)

    def _apply(self, image: torch.Tensor, params: ImagingNoiseParams) -> torch.Tensor:
        if self.isp == "unprocess":
            linear = unprocessing.unprocess(image, params.isp, mosaic=True, check_input=False)
            raw = linear * (self.white_level / params.ratio.reshape(-1, 1, 1, 1))
            noisy = self.add_noise(raw, params)
            linear = torch.clamp(noisy * (params.ratio.reshape(-1, 1, 1, 1) / self.white_level), 0.0, 1.0)
            return unprocessing.process(linear, params.isp, tuple(image.shape[-2:]), check_input=False)
        return gamma_isp.noisy_capture(image, params.ratio, params.noise_seed, self.bit_depth, **self._noise_terms(params, image))

    def add_noise(self, raw_dn: torch.Tensor, params: ImagingNoiseParams) -> torch.Tensor:
        """The configured noise on a raw frame in DN, shape ``(B, C, H, W)``; deterministic given params.

        Uniforms are counter-based, from ``params.noise_seed`` (``functional.noise.counter_noise``):
        the same on CPU (fused kernel) and CUDA (torch ops), to float rounding.
        """
        return fn.counter_noise(raw_dn, params.noise_seed, **self._noise_terms(params, raw_dn))

    def _noise_terms(self, params: ImagingNoiseParams, like: torch.Tensor) -> dict:
        """The keyword arguments of ``functional.noise.counter_noise`` for this configuration and a
        raw (or image) laid out like ``like`` (the colour bias follows its layout)."""
        read, read_scale = fn.READ_NONE, None
        if self.noise.endswith("+N") or self.noise == "N":
            read, read_scale = fn.READ_GAUSSIAN, params.gaussian_scale
        elif self.noise.endswith("TL"):
            read, read_scale = fn.READ_TUKEY, params.tukey_scale
        return {
            "gain": params.gain if self.noise.startswith("P") else None,
            "read": read,
            "read_scale": read_scale,
            "tukey_lambda": params.tukey_lambda,
            "row_scale": params.row_scale if self.row else None,
            "bias_dn": _color_bias_dn(self.profiles.color_bias(params.camera_index, params.gain), like) if self.color_bias else None,
            "quantize": self.quantize,
            "exact_below": self.exact_poisson_below,
        }

    def config(self) -> dict:
        """JSON-safe constructor arguments; ``ImagingNoise(**config)`` rebuilds this transform.

        Built-in cameras are named; user profiles are stored whole.
        """
        from ..cameras import get_camera

        def camera(p):
            builtin = p.name in list_cameras() and get_camera(p.name, p.profile) == p
            return p.name if builtin and p.profile == "Profile-1" else p.to_dict()

        settings = self.settings.to_dict()
        ranges = {k: settings.pop(k) for k in ("gain_range", "ratio_range")}
        return {**ranges, "cameras": [camera(p) for p in self.profiles.profiles], **settings}

    def _repr_head(self) -> str:
        """The cameras, unless they are the default (ELD's five)."""
        return "" if list(self.cameras) == list_cameras() else f"cameras={list(self.cameras)}"


def _profiles(cameras) -> list:
    """The ``cameras`` argument resolved to profiles; errors are prefixed ``cameras[i]``."""
    profiles = []
    for i, camera in enumerate(_camera_list(cameras)):
        try:
            profiles.append(resolve_camera(camera))
        except (TypeError, ValueError) as error:
            raise (TypeError if isinstance(error, TypeError) else ValueError)(f"cameras[{i}]: {error}") from None
    return profiles


def _camera_list(cameras) -> list:
    """The ``cameras`` argument as a list: None gives ELD's five; one name, path, profile or
    profile dict gives a list of one (a string is never split into characters)."""
    if cameras is None:
        return list_cameras()
    if isinstance(cameras, (str, bytes, dict)) or not hasattr(cameras, "__iter__"):
        return [cameras]
    return list(cameras)


def _color_bias_dn(bias: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """Colour bias ``(B, 4)`` (DN at Bayer sites (0, 0), (0, 1), (1, 1), (1, 0)) laid out like the
    raw ``like``: per channel ``(B, 4)`` for the packed R, Gr, Gb, B mosaic ``(B, 4, h, w)`` and
    ``(B, 3)`` for RGB ``(B, 3, H, W)`` (R, mean of the two G, B); tiled ``(B, 1, H, W)`` over a
    full mosaic ``(B, 1, H, W)``."""
    bias = bias.to(like.device, like.dtype)
    b, channels, height, width = like.shape
    if channels == 1:
        tile = bias[:, [0, 1, 3, 2]].reshape(b, 1, 2, 2)
        return tile.repeat(1, 1, (height + 1) // 2, (width + 1) // 2)[..., :height, :width]
    if channels == 4:
        return bias[:, [0, 1, 3, 2]]
    return torch.stack([bias[:, 0], (bias[:, 1] + bias[:, 3]) / 2, bias[:, 2]], dim=1)
