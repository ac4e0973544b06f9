"""Helpers of the browser tests: Debian's Chromium driven by Playwright, pixels, the console's camera.

Playwright's own browser download is not used: the tests launch the system's ``chromium`` (installed
by ``make test``), headless, with software WebGL (SwiftShader) and without the sandbox (root).
Screenshots go to ``out/screenshots/`` at the top of the repository (ignored by git), for a person
to look at.
"""

from __future__ import annotations

import io
import math
import os
import shutil
from pathlib import Path

import numpy as np

SCREENSHOTS = Path(__file__).resolve().parent.parent / "out" / "screenshots"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]


def chromium_path() -> str | None:
    """The system's Chromium: $ROBUSTIK_CHROMIUM, else chromium (or chromium-browser) on PATH."""
    explicit = os.environ.get("ROBUSTIK_CHROMIUM")
    if explicit:
        return explicit
    return shutil.which("chromium") or shutil.which("chromium-browser")


def launch(playwright):  # type: ignore[no-untyped-def]
    """A headless Chromium with software WebGL."""
    path = chromium_path()
    assert path, "chromium is not installed: `make test` installs it (apt-get install chromium)"
    return playwright.chromium.launch(executable_path=path, headless=True, args=CHROMIUM_ARGS)


def pixels(png: bytes) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a PNG screenshot."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def drawn_fraction(image: np.ndarray, background: tuple[int, int, int] | None = None) -> float:
    """The share of pixels that differ by more than 40 (sum over RGB) from the background colour.

    The background is the most common colour of the image unless given.
    """
    flat = image.reshape(-1, 3).astype(int)
    if background is None:
        values, counts = np.unique(flat, axis=0, return_counts=True)
        background = tuple(values[int(np.argmax(counts))])
    return float(np.mean(np.abs(flat - np.array(background)).sum(axis=1) > 40))


def changed_fraction(a: np.ndarray, b: np.ndarray) -> float:
    """The share of pixels that differ by more than 40 (sum over RGB) between two images."""
    return float(np.mean(np.abs(a.astype(int) - b.astype(int)).sum(axis=1 if a.ndim == 2 else 2) > 40))


def project(camera, point, width: float, height: float) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Pixel of a world point in a viser client's view (its camera as the browser reported it)."""
    eye = np.asarray(camera.position, dtype=float)
    at = np.asarray(camera.look_at, dtype=float)
    up = np.asarray(camera.up_direction, dtype=float)
    f = at - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(point, dtype=float) - eye
    x, y, z = d @ r, d @ u, d @ f
    t = math.tan(camera.fov / 2.0)
    ndc_x = x / (z * t * (width / height))
    ndc_y = y / (z * t)
    return (0.5 * (ndc_x + 1.0) * width, 0.5 * (1.0 - ndc_y) * height)


def save(name: str, png: bytes) -> Path:
    """Write a screenshot under out/screenshots/ (for a person to look at)."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / name
    path.write_bytes(png)
    return path


def wait_until(predicate, timeout: float = 10.0, step: float = 0.05) -> bool:  # type: ignore[no-untyped-def]
    """Poll ``predicate`` until it is true or ``timeout`` seconds have passed; returns its last value."""
    import time

    deadline = time.monotonic() + timeout
    while True:
        value = bool(predicate())
        if value or time.monotonic() > deadline:
            return value
        time.sleep(step)


def drag(page, start: tuple[float, float], end: tuple[float, float], steps: int = 12, during=None):  # type: ignore[no-untyped-def]
    """A mouse drag in the page from ``start`` to ``end`` (pixels); ``during()`` is called mid-drag."""
    import time

    page.mouse.move(*start)
    page.mouse.down()
    seen = None
    for k in range(1, steps + 1):
        page.mouse.move(
            start[0] + (end[0] - start[0]) * k / steps, start[1] + (end[1] - start[1]) * k / steps
        )
        time.sleep(0.03)
        if k == steps // 2 and during is not None:
            seen = during()
    time.sleep(0.3)
    page.mouse.up()
    return seen
