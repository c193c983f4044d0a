"""Red-mark detection in a camera image with OpenCV."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Red wraps around hue 0 in OpenCV's 0-179 hue scale, so it takes two ranges.
RED_HUE_RANGES = ((0, 10), (170, 179))
MIN_SATURATION = 120
MIN_VALUE = 60
MIN_AREA_PX = 6  # a mark smaller than this is indistinguishable from noise


@dataclass(frozen=True)
class MarkDetection:
    found: bool
    cx: float | None  # centroid / image width, 0..1
    cy: float | None  # centroid / image height, 0..1
    area_px: int
    reason: str

    def centre(self) -> tuple[float, float]:
        """(cx, cy) of a found mark; ValueError, with the reason, when none was found."""
        if self.cx is None or self.cy is None:
            raise ValueError(f"no mark: {self.reason}")
        return self.cx, self.cy


def red_mask(image_rgb: np.ndarray) -> np.ndarray:
    """Binary mask ``(H,W)`` uint8 of red pixels in an RGB image ``(H,W,3)`` uint8."""
    import cv2  # OpenCV: where an image is decoded or searched

    hsv = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2HSV)
    mask = np.zeros(hsv.shape[:2], np.uint8)
    for lo, hi in RED_HUE_RANGES:
        mask |= cv2.inRange(hsv, (lo, MIN_SATURATION, MIN_VALUE), (hi, 255, 255))
    kernel = np.ones((3, 3), np.uint8)
    # Opening drops speckle; closing fills small holes (glare) inside the mark.
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    return cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)


def detect_mark(image_rgb: np.ndarray) -> MarkDetection:
    """Centroid of the largest red blob in ``image_rgb`` ``(H,W,3)`` uint8, normalised to 0..1.

    Coordinates follow the camera model's convention: pixel i spans [i, i+1), so its centre is
    i + 0.5.
    """
    import cv2  # OpenCV: where an image is decoded or searched

    if image_rgb.ndim != 3 or image_rgb.shape[2] != 3 or image_rgb.dtype != np.uint8:
        raise ValueError(f"expected an RGB uint8 image (H, W, 3), got {image_rgb.dtype} {image_rgb.shape}")
    height, width = image_rgb.shape[:2]
    mask = red_mask(image_rgb)
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count <= 1:
        return MarkDetection(False, None, None, 0, "no red pixels in the image")
    areas = stats[1:, cv2.CC_STAT_AREA]
    best = int(np.argmax(areas)) + 1
    area = int(stats[best, cv2.CC_STAT_AREA])
    if area < MIN_AREA_PX:
        return MarkDetection(False, None, None, area, f"largest red blob has {area} px, fewer than {MIN_AREA_PX}")
    u, v = centroids[best]
    return MarkDetection(True, float((u + 0.5) / width), float((v + 0.5) / height), area, "ok")


# Pepper's cameras give at most 2560×1920; four times that is still a plausible upload.
MAX_IMAGE_PIXELS = 4 * 2560 * 1920
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_FRAME_MARKERS = set(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}  # SOFn; C4/C8/CC are not frames


def image_size(data: bytes) -> tuple[int, int]:
    """(width, height) declared by a PNG's IHDR or a JPEG's frame header, read without decoding."""
    if data.startswith(PNG_SIGNATURE) and len(data) >= 24 and data[12:16] == b"IHDR":
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data.startswith(b"\xff\xd8"):
        at = 2
        while at + 9 <= len(data):
            if data[at] != 0xFF:
                break
            marker, length = data[at + 1], int.from_bytes(data[at + 2 : at + 4], "big")
            if marker in JPEG_FRAME_MARKERS:
                return int.from_bytes(data[at + 7 : at + 9], "big"), int.from_bytes(data[at + 5 : at + 7], "big")
            at += 2 + length
        raise ValueError("a JPEG without a readable frame header")
    raise ValueError("the file is not a PNG or JPEG image")


def decode_image(data: bytes) -> np.ndarray:
    """PNG/JPEG bytes → RGB uint8 ``(H,W,3)``; raises ValueError naming the problem.

    The declared size is checked before decoding, so a small file cannot claim gigabytes."""
    import cv2  # OpenCV: where an image is decoded or searched

    width, height = image_size(data)
    if width * height > MAX_IMAGE_PIXELS:
        raise ValueError(f"{width}×{height} pixels is more than the {MAX_IMAGE_PIXELS:,} accepted")
    array = np.frombuffer(data, np.uint8)
    bgr = cv2.imdecode(array, cv2.IMREAD_COLOR) if array.size else None
    if bgr is None:
        raise ValueError("the file is not a PNG or JPEG image OpenCV can decode")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def encode_png(image_rgb: np.ndarray) -> bytes:
    import cv2  # OpenCV: where an image is decoded or searched

    ok, buf = cv2.imencode(".png", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()
