"""Choice of MuJoCo's offscreen OpenGL backend (``MUJOCO_GL``); imports neither mujoco nor numpy.

MuJoCo reads ``MUJOCO_GL`` once, when :mod:`mujoco` is first imported, and with it unset
it picks GLFW, which needs a display. Any code that may import :mod:`mujoco` before
:mod:`vsasfm.vision.render` (e.g. a MuJoCo physics plant) should therefore call
:func:`select_gl_backend` first -- or the environment should set ``MUJOCO_GL`` (CI does).
"""

from __future__ import annotations

import os
import subprocess
import sys

__all__ = ["APT_PACKAGES", "INSTALL_HINT", "RenderBackendError", "choose_backend",
           "probe_backend", "select_gl_backend"]

#: Debian 12 packages per backend (what ``.ci/run`` must ``apt-get install``).
APT_PACKAGES: dict[str, tuple[str, ...]] = {
    "egl": ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "libgbm1"),
    "osmesa": ("libosmesa6",),
}

INSTALL_HINT = (
    "Install a headless OpenGL backend (Debian/Ubuntu, as root):\n"
    "  EGL (preferred):  apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1"
    "   and export MUJOCO_GL=egl\n"
    "  OSMesa:           apt-get install -y libosmesa6   and export MUJOCO_GL=osmesa\n"
    "MUJOCO_GL must be set before `mujoco` is first imported (call "
    "vsasfm.vision.backend.select_gl_backend() first, or export it). PyOpenGL, a pip "
    "dependency of mujoco, is needed too. See src/vsasfm/vision/README_backend.txt."
)


class RenderBackendError(RuntimeError):
    """No usable offscreen OpenGL backend: the message says what to install / set."""


_PROBE_CODE = r"""
import mujoco
m = mujoco.MjModel.from_xml_string(
    '<mujoco><worldbody><geom type="sphere" size=".1"/></worldbody></mujoco>')
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 8, 8)
r.update_scene(d)
r.render()
r.close()
print("ok")
"""


def probe_backend(name: str, timeout: float = 60.0) -> bool:
    """True if a child interpreter renders one 8x8 frame with ``MUJOCO_GL=name``."""
    env = dict(os.environ, MUJOCO_GL=name)
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        res = subprocess.run([sys.executable, "-c", _PROBE_CODE], env=env, timeout=timeout,
                             capture_output=True, text=True, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return res.returncode == 0 and res.stdout.strip().endswith("ok")


def choose_backend(probe: bool = True) -> str:
    """``"egl"`` if it renders (probed in a child interpreter), else ``"osmesa"`` if that
    does, else ``"egl"``; ``"egl"`` without probing when ``probe`` is False. No side effect."""
    if not probe or probe_backend("egl"):
        return "egl"
    if probe_backend("osmesa"):
        return "osmesa"
    return "egl"


def select_gl_backend(probe: bool = True) -> str:
    """Choose ``MUJOCO_GL`` and export it; call before :mod:`mujoco` is first imported.

    A value already in the environment is respected as is. Otherwise ``"egl"`` is used if a
    child interpreter can render one frame with it, else ``"osmesa"`` (probed the same way),
    else ``"egl"`` (rendering will then raise :class:`RenderBackendError`). The probe costs
    ~0.5 s; the choice is written to ``os.environ`` so child processes (workers) inherit it
    and skip the probe. ``PYOPENGL_PLATFORM`` is set to match when it is unset. With
    ``probe=False`` the unset case gives ``"egl"`` directly.

    What works on Debian 12 (bookworm), CPU only (Mesa 22.3 llvmpipe) -- measured:

    - EGL: ``apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1`` and
      ``export MUJOCO_GL=egl`` (already in the project's base image). MuJoCo's EGL context
      uses the EGL "device" platform (Mesa's software device), no X server.
    - OSMesa (fallback): ``apt-get install -y libosmesa6`` and ``export MUJOCO_GL=osmesa``.

    ``LP_NUM_THREADS`` (llvmpipe rasterizer threads, default = number of cores) may be set
    to bound the CPU the renderer takes.
    """
    val = os.environ.get("MUJOCO_GL", "").strip()
    if val:
        chosen = val.lower()
    elif "mujoco" in sys.modules:
        # too late for this process: mujoco already picked GLFW; vsasfm.vision.render
        # switches the context class on first use (or explains why it cannot)
        return ""
    else:
        chosen = choose_backend(probe)
    os.environ["MUJOCO_GL"] = chosen
    if chosen in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
    return chosen
