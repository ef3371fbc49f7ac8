"""Numbers shared by the torch ops (:mod:`daynight_aug.functional`) and their fused CPU kernels
(:mod:`daynight_aug.functional.kernels`).

Plain Python numbers only: this module imports nothing, so the kernels depend on numpy, numba
and this module alone, and a kernel and its torch path cannot drift apart on a constant.
"""

# -- counter-based RNG (daynight_aug._rng; SplitMix64, Steele, Lea & Flood, OOPSLA 2014) ------
GAMMA = 0x9E3779B97F4A7C15  # the golden-ratio Weyl increment
MIX_1 = 0xBF58476D1CE4E5B9  # SplitMix64 finaliser multipliers (Stafford's "Mix13")
MIX_2 = 0x94D049BB133111EB
UNIFORM_BITS = 24  # float32 uniforms on the grid k * 2**-24, as torch.rand gives
UNIFORM_FLOOR = 2.0**-25  # the value that replaces 0: half a grid step

# -- colour and light sources (functional.color, functional.flare) ---------------------------
POW_FLOOR = 1e-8  # floor of safe_pow's base: keeps log() finite
BANK_GAMMA = 2.2  # encoding gamma of the light-source banks' 8-bit images
LUMA = (0.2126, 0.7152, 0.0722)  # Rec. 709 / sRGB luminance weights of linear RGB

# -- the paper's gamma ISP (functional.isp) ----------------------------------------------------
G_N = 1 / 2.2  # encoding gamma g_n (paper Sec. 3.4, ELD)
ISP_POW_FLOOR = 1e-12  # floor of the ISP's powers: (1e-12) ** (1 / 2.2) = 3.5e-6, below an 8-bit step

# -- sensor noise (functional.noise; ELD, Wei et al. CVPR 2020) ------------------------------
EXACT_POISSON_BELOW = 64.0  # electrons below which Poisson counts are drawn exactly
STREAM_SHOT, STREAM_READ, STREAM_ROW = 0, 1, 2  # counter streams of one sample's noise
READ_NONE, READ_GAUSSIAN, READ_TUKEY = 0, 1, 2  # read-noise kinds
PACKED_CHANNELS = 4  # a raw frame of 4 channels is a packed RGGB mosaic (unprocess.mosaic)
TABLE_LAMBDA_STEP = 1.0 / 32.0  # lambda step of the exact Poisson sampler's bracketing tables
SHIFT_TERMS = 7  # Poisson(h) terms kept when shifting a tabulated CDF by h < 1/32: P(B >= 7) < 1e-14

# Giles (2010), "Approximating the erfinv function" (GPU Computing Gems Jade, ch. 10): the
# single-precision polynomials of erfinv(x) / x in w = -log(1 - x**2), relative error < 4e-7;
# times sqrt(2) they give the standard normal quantile. Highest degree first.
ERFINV_CENTRAL = (2.81022636e-08, 3.43273939e-07, -3.5233877e-06, -4.39150654e-06, 0.00021858087,
                  -0.00125372503, -0.00417768164, 0.246640727, 1.50140941)
ERFINV_TAIL = (-0.000200214257, 0.000100950558, 0.00134934322, -0.00367342844, 0.00573950773,
               -0.0076224613, 0.00943887047, 1.00167406, 2.83297682)
SQRT_2 = 1.4142135623730951
NORMAL_CENTRAL = tuple(c * SQRT_2 for c in ERFINV_CENTRAL)
NORMAL_TAIL = tuple(c * SQRT_2 for c in ERFINV_TAIL)
NORMAL_TAIL_FROM = 5.0  # w at which the tail polynomial takes over
