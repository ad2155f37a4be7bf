"""The paper's joint solid rendering: the skull solid-shaded through the fitted camera with the photograph
on a semi-transparent polygon in front of it; landmarks on top; and an outline mode.

Equivalence (why the photograph is composed in numpy): the paper puts the photograph, texture-mapped on a
polygon that fills the view, in front of the skull with opacity α. OpenGL's "over" blending
(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA) of that polygon, drawn last, gives at every pixel
    out = α · photo + (1 − α) · (skull where the skull was drawn, else the background),
and with the texture sampled 1:1 at the pixel centres the photo term is the photograph's own pixel.
So we render the skull once (colour + depth) and compute that same sum in numpy: the result is the
polygon's, for any α, without a second pass, and the skull rendering is reused for every frame of the
fade and sweep views. tests/test_render_overlay.py renders the textured polygon in pyrender and checks
that the two agree (up to pyrender's sRGB-in / gamma-2.2-out shader, a few levels of 255).
"""
from __future__ import annotations

import numpy as np
import trimesh

from digibot.schemas import PinholeCamera
from fitting import camera as camlib
from render import gl

BACKGROUND_RGB = (0, 0, 0)  # behind the skull: what α = 0 shows where there is no bone

# OpenCV draws in BGR order on our RGB arrays, so colours here are given as RGB and used as is.
FACE_RGB = (40, 230, 60)  # observed facial landmarks
SKULL_RGB = (255, 60, 200)  # projected cranial landmarks
RESIDUAL_RGB = (255, 230, 40)
LABEL_RGB = (255, 255, 255)
SILHOUETTE_RGB = (255, 40, 40)
EDGE_RGB = (255, 220, 60)


def skull_lighting() -> gl.Look:
    """Solid shading that shows the bone's form: a key light from the upper left, a weaker headlight."""
    return gl.Look(
        rgb=gl.BONE_RGB,
        roughness=0.8,
        ambient=0.18,
        lights=[gl.Light((0.45, 0.55, 1.0), 2.2), gl.Light((0.0, 0.0, 1.0), 1.4), gl.Light((-0.6, -0.2, 0.8), 0.5)],
    )


def render_skull(mesh: trimesh.Trimesh, cam: PinholeCamera) -> gl.Rendering:
    """The skull mesh solid-shaded through the camera (colour, depth, mask at the camera's size). A mesh with
    vertex colours (a merged scan marks its filled holes so: processing/passes.py) is drawn in them."""
    look = skull_lighting()
    if getattr(mesh.visual, "kind", None) == "vertex":
        look.vertex_rgb = np.asarray(mesh.visual.vertex_colors, float)[:, :3] / 255.0
    return gl.render(mesh, cam, look)


def _check_photo(photo: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    photo = np.asarray(photo)
    if photo.ndim == 2:
        photo = np.repeat(photo[..., None], 3, axis=2)
    if photo.ndim != 3 or photo.shape[2] not in (3, 4):
        raise ValueError(f"photograph must be H×W×3 RGB, got shape {photo.shape}")
    if photo.shape[:2] != tuple(shape):
        raise ValueError(
            f"photograph is {photo.shape[1]}×{photo.shape[0]} px but the camera is {shape[1]}×{shape[0]} px"
        )
    return photo[..., :3]


def compose(photo: np.ndarray, skull: gl.Rendering, alpha: float) -> np.ndarray:
    """The photograph on a polygon of opacity `alpha` in front of the rendered skull (see module doc).
    alpha = 0: the pure skull rendering; alpha = 1: the pure photograph. `photo`: (H, W[, 3]) of the rendering's
    size; returns (H, W, 3) uint8 RGB."""
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"photo opacity alpha must lie in [0, 1], got {alpha}")
    photo = _check_photo(photo, skull.rgb.shape[:2])
    under = skull.rgb.astype(np.float32)
    under[~skull.mask] = BACKGROUND_RGB
    out = alpha * photo.astype(np.float32) + (1.0 - alpha) * under
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def paper_polygon(mesh: trimesh.Trimesh, cam: PinholeCamera, photo: np.ndarray, alpha: float) -> np.ndarray:
    """The paper's rendering done literally, in one OpenGL pass: the solid skull, then the photograph
    texture-mapped on a polygon filling the view just beyond the near plane, blended with opacity `alpha`.
    The reference that `compose` is checked against (tests) and timed against (bench/render.py). pyrender's
    shader reads the texture as sRGB and writes gamma 2.2, so its photo term differs from the photograph by
    up to a few levels of 255. `photo`: (H, W, 3) of the camera's size; returns (H, W, 3) uint8 RGB."""
    import pyrender

    photo = _check_photo(photo, (cam.height_px, cam.width_px))
    look = skull_lighting()
    znear, zfar = camlib.depth_range(cam, trimesh.bounds.corners(mesh.bounds))
    zp = znear * 1.01
    w, h = cam.width_px, cam.height_px
    # the polygon's corners: the image's outer pixel edges back-projected to depth zp
    uv = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
    pc = np.c_[(uv[:, 0] - cam.cx_px) * zp / cam.focal_px, (uv[:, 1] - cam.cy_px) * zp / cam.focal_px, [zp] * 4]
    r, t = camlib.rt(cam)
    corners = (pc - t) @ r
    tex_uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float)  # glTF: image row 0 at v = 1
    nearest = 9728  # GL_NEAREST: texel centres coincide with pixel centres, sample them as they are
    tex = pyrender.Texture(source=np.ascontiguousarray(photo), source_channels="RGB",
                           sampler=pyrender.Sampler(magFilter=nearest, minFilter=nearest))
    # emissive texture, black metallic base: the polygon shows the photograph unlit, alpha from the factor
    mat = pyrender.MetallicRoughnessMaterial(baseColorFactor=(0.0, 0.0, 0.0, alpha), metallicFactor=1.0,
                                             roughnessFactor=1.0, emissiveTexture=tex, emissiveFactor=(1.0, 1.0, 1.0),
                                             alphaMode="BLEND", doubleSided=True)
    idx = [0, 1, 2, 0, 2, 3]
    quad = pyrender.Mesh([pyrender.Primitive(positions=corners[idx], texcoord_0=tex_uv[idx], material=mat, mode=4)])
    bone = pyrender.MetallicRoughnessMaterial(baseColorFactor=(*look.rgb, 1.0), metallicFactor=look.metallic,
                                              roughnessFactor=look.roughness, doubleSided=look.double_sided)
    scene = pyrender.Scene(bg_color=(0, 0, 0, 0), ambient_light=(look.ambient,) * 3)
    scene.add(pyrender.Mesh.from_trimesh(mesh, material=bone, smooth=look.smooth))
    scene.add(quad)
    scene.add(gl.gl_camera(cam, znear, zfar), pose=gl.gl_pose(cam))
    for light in look.lights:
        scene.add(pyrender.DirectionalLight(color=light.rgb, intensity=light.intensity),
                  pose=gl._light_pose(cam, light.direction_cam))
    renderer = pyrender.OffscreenRenderer(w, h)
    try:
        rgb, _ = renderer.render(scene)
    finally:
        renderer.delete()
    return np.ascontiguousarray(rgb[..., :3])


def _scale(img: np.ndarray) -> float:
    """Line widths and text sizes grow with the image, so a 4000 px overlay reads like a 1000 px one."""
    return max(img.shape[:2]) / 1000.0


Point = tuple[float, float] | None


def draw_landmarks(img: np.ndarray, pairs: list[tuple[str, Point, Point]], labels: bool = True) -> np.ndarray:
    """Draw (name, facial px, projected cranial px) triples: facial landmarks as green circles, projected
    cranial landmarks as magenta crosses, the residual vector from the cranial point to its facial
    partner as a yellow arrow, and the name beside it. Either point may be None. `img`: (H, W, 3) uint8 RGB;
    returns a drawn copy."""
    import cv2

    out = np.ascontiguousarray(img.copy())
    s = _scale(out)
    th = max(1, round(2 * s))
    rad = max(3, round(7 * s))
    ok = lambda p: p is not None and bool(np.all(np.isfinite(p)))
    fix = lambda p: (int(round(p[0] * 16)), int(round(p[1] * 16)))  # cv2 shift=4: 1/16 px
    for _, face, skull in pairs:
        if ok(face) and ok(skull):
            cv2.arrowedLine(out, fix(skull), fix(face), RESIDUAL_RGB, th, cv2.LINE_AA, 4, tipLength=0.25)
    for _, face, _ in pairs:
        if ok(face):
            cv2.circle(out, fix(face), rad * 16, FACE_RGB, th, cv2.LINE_AA, 4)
    for _, _, skull in pairs:
        if ok(skull):
            at = (round(skull[0]), round(skull[1]))
            cv2.drawMarker(out, at, SKULL_RGB, cv2.MARKER_CROSS, 2 * rad, th, cv2.LINE_AA)
    if labels:
        for name, face, skull in pairs:
            q = face if ok(face) else skull
            if not ok(q):
                continue
            org = (round(q[0] + 1.6 * rad), round(q[1] - 0.6 * rad))
            cv2.putText(out, name, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45 * s, (0, 0, 0), th + 2, cv2.LINE_AA)
            cv2.putText(out, name, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45 * s, LABEL_RGB, max(1, th - 1), cv2.LINE_AA)
    return out


def draw_legend(img: np.ndarray) -> np.ndarray:
    """A key in the top-left corner of `img` ((H, W, 3) uint8 RGB): what the circles, crosses and arrows mean;
    returns a drawn copy."""
    import cv2

    out = np.ascontiguousarray(img.copy())
    s = _scale(out)
    th, rad, fs = max(1, round(2 * s)), max(3, round(7 * s)), 0.5 * s
    line = round(28 * s)
    x0, y0 = round(12 * s), round(12 * s)
    rows = [("facial landmark (photograph)", "circle"), ("cranial landmark, fitted projection", "cross"),
            ("residual: cranial -> facial", "arrow")]
    w = round(330 * s)
    box = out[y0 : y0 + line * len(rows) + round(10 * s), x0 : x0 + w]
    box[:] = (0.35 * box).astype(np.uint8)  # darken behind the text so it reads on any photograph
    for i, (text, kind) in enumerate(rows):
        cy, cx = y0 + round(18 * s) + i * line, x0 + round(18 * s)
        if kind == "circle":
            cv2.circle(out, (cx, cy), rad, FACE_RGB, th, cv2.LINE_AA)
        elif kind == "cross":
            cv2.drawMarker(out, (cx, cy), SKULL_RGB, cv2.MARKER_CROSS, 2 * rad, th, cv2.LINE_AA)
        else:
            cv2.arrowedLine(out, (cx - rad, cy), (cx + rad, cy), RESIDUAL_RGB, th, cv2.LINE_AA, tipLength=0.4)
        cv2.putText(out, text, (cx + 2 * rad, cy + round(6 * s)), cv2.FONT_HERSHEY_SIMPLEX, fs, LABEL_RGB,
                    max(1, th - 1), cv2.LINE_AA)
    return out


def silhouette(mask: np.ndarray, width_px: int = 1) -> np.ndarray:
    """The outline of a (H, W) bool mask: pixels of the mask with a neighbour outside it (grown to `width_px`),
    as a (H, W) bool mask."""
    import cv2

    m = mask.astype(np.uint8)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * width_px + 1, 2 * width_px + 1))
    return cv2.morphologyEx(m, cv2.MORPH_GRADIENT, k).astype(bool)


def inner_edges(skull: gl.Rendering) -> np.ndarray:
    """Edges inside the skull's silhouette: orbits, nasal aperture, teeth, sutures of shading (Canny on
    the shaded rendering) and depth steps (where one part of the skull occludes another): a (H, W) bool mask."""
    import cv2

    gray = cv2.cvtColor(skull.rgb, cv2.COLOR_RGB2GRAY)
    gray = cv2.GaussianBlur(gray, (0, 0), max(0.8, 1.2 * _scale(gray)))
    edges = cv2.Canny(gray, 40, 100) > 0
    z = skull.depth_mm
    zz = np.where(skull.mask, z, 0)
    step = np.zeros_like(skull.mask)
    dz = np.abs(np.diff(zz, axis=1)) > 0.03 * np.maximum(zz[:, 1:], 1)
    step[:, 1:] |= dz
    dz = np.abs(np.diff(zz, axis=0)) > 0.03 * np.maximum(zz[1:, :], 1)
    step[1:, :] |= dz
    interior = cv2.erode(skull.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    return (edges | step) & interior


def outline(photo: np.ndarray, skull: gl.Rendering) -> np.ndarray:
    """Outline mode: the skull's silhouette (red) and inner edges (yellow) drawn over the photograph ((H, W[, 3])
    of the rendering's size); returns (H, W, 3) uint8 RGB."""
    import cv2

    out = np.ascontiguousarray(_check_photo(photo, skull.rgb.shape[:2]).copy())
    w = max(1, round(1.5 * _scale(out)))
    edges = inner_edges(skull)
    if w > 1:
        edges = cv2.dilate(edges.astype(np.uint8), np.ones((w, w), np.uint8)).astype(bool)
    out[edges] = EDGE_RGB
    out[silhouette(skull.mask, w)] = SILHOUETTE_RGB
    return out


def short_label(name: str) -> str:
    """The usual abbreviation of a landmark (n', ex L, ans, ...) where fitting.landmarks knows it."""
    from fitting.landmarks import CRANIAL, FACIAL

    d = FACIAL.get(name) or CRANIAL.get(name)
    return d.abbr if d else name


def landmark_pairs(case, fit) -> list[tuple[str, Point, Point]]:
    """What to draw for a fitted case: each fitted pair as the fit reports it (observed facial point,
    projected cranial point with its tissue offset); facial landmarks the fit did not use, alone; cranial
    landmarks without a fitted pair, their bone point projected through the fitted camera. Labels are
    the landmarks' abbreviations."""
    from fitting.landmarks import CRANIAL_OF

    pairs = [(short_label(r.name), tuple(r.observed_px), tuple(r.projected_px)) for r in fit.residuals]
    used = {r.name for r in fit.residuals}
    used |= {CRANIAL_OF[n] for n in list(used) if n in CRANIAL_OF}
    for lm in case.face_landmarks:
        if lm.name not in used:
            pairs.append((short_label(lm.name), tuple(lm.uv_px), None))
    rest = [lm for lm in case.skull_landmarks if lm.name not in used]
    if rest:
        uv = camlib.project(fit.camera, np.array([lm.xyz_mm for lm in rest]))
        pairs += [(short_label(lm.name), None, tuple(map(float, p))) for lm, p in zip(rest, uv)]
    return pairs


# ---------------------------------------------------------------- a fitted case


def load_mesh(path) -> trimesh.Trimesh:
    """The checked reader: a corrupt, empty or faceless file or a NaN vertex is a ValueError naming the file."""
    from processing.mesh import load_mesh as read_mesh

    return read_mesh(path)


def case_photo_ref(case):
    """The photograph the overlay is drawn on: the enhanced one where the case has it, else the original."""
    return case.photo.enhanced or case.photo.original


LANDMARKS_ONLY_GREY = 128  # the canvas of a case with no photograph (photo.landmarks_only)


def _map_pairs(chain, pairs: list[tuple[str, Point, Point]]) -> list[tuple[str, Point, Point]]:
    """(name, facial px, cranial px) triples carried from the original's pixels into the enhanced image's."""
    from processing.enhance import to_enhanced

    def move(p):
        return None if p is None else tuple(map(float, to_enhanced(chain, p)))

    return [(n, move(f), move(c)) for n, f, c in pairs]


class Superimposition:
    """A fitted case ready to draw: the photograph and the skull rendered once through the fitted camera.

    The fit lives in the original photograph's pixels. Where the case has an enhanced photograph, the
    overlay is drawn on it: the camera is carried through the chain's crops and rotations
    (processing.enhance.camera_to_enhanced, exact) and so are the landmarks (to_enhanced). `camera` is
    the camera of the image drawn on; `photo` that image (H, W, 3)."""

    def __init__(self, case, fit, mesh: trimesh.Trimesh | None = None, photo: np.ndarray | None = None, base=None):
        from digibot.imageio import read_rgb as read_png

        self.case, self.fit = case, fit
        chain = list(case.photo.chain) if case.photo.enhanced is not None else []
        source = None
        if photo is None and case.photo.landmarks_only:
            photo = np.full((fit.camera.height_px, fit.camera.width_px, 3), LANDMARKS_ONLY_GREY, np.uint8)
            chain = []
        elif photo is None:
            ref = case_photo_ref(case)
            ref.verify(base)  # chain of custody: the bytes must be those the case recorded
            source = ref.resolve(base)
            photo = read_png(source)
        if mesh is None:
            case.skull.verify(base)
            mesh = load_mesh(case.skull.resolve(base))
        from processing.enhance import camera_to_enhanced

        self.camera = camera_to_enhanced(chain, fit.camera) if chain else fit.camera
        try:
            self.photo = _check_photo(photo, (self.camera.height_px, self.camera.width_px))
        except ValueError as e:  # name the file when it came from the case
            raise ValueError(f"{source}: {e}" if source is not None else str(e)) from e
        self.mesh, self.chain = mesh, chain
        self.skull = render_skull(mesh, self.camera)
        pairs = landmark_pairs(case, fit)
        self.pairs = _map_pairs(chain, pairs) if chain else pairs

    @property
    def render_s(self) -> float:
        """Seconds the skull rendering took."""
        return self.skull.seconds

    def overlay(self, alpha: float = 0.5, landmarks: bool = True, labels: bool = True) -> np.ndarray:
        """The photograph at opacity `alpha` over the skull, landmarks and legend on top: RGB (H, W, 3)."""
        img = compose(self.photo, self.skull, alpha)
        return draw_legend(draw_landmarks(img, self.pairs, labels)) if landmarks else img

    def outline(self, landmarks: bool = True) -> np.ndarray:
        """The skull's silhouette and edges over the photograph: RGB (H, W, 3)."""
        img = outline(self.photo, self.skull)
        return draw_landmarks(img, self.pairs, labels=False) if landmarks else img

    def uncertainty(self, alpha: float = 0.5) -> tuple[np.ndarray, str]:
        """The overlay with the 95 % band about the skull's outline and each landmark's 95 % ellipse
        (render/uncertainty.py): RGB (H, W, 3), and a note where the fit has no band (else empty)."""
        from render import uncertainty as U

        polys, note = U.polygons(self.fit, self.mesh.vertices, self.mesh.faces, self.chain)
        img = U.draw(compose(self.photo, self.skull, alpha), polys)
        return U.legend(img, note, U.largest_ellipse_px(polys)), note
