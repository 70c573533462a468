"""THE data module of the face regions: closed loops of MediaPipe Face Mesh landmark indices.

Each region is a closed polygon (loop) of landmark indices into the 468-point MediaPipe Face
Mesh (= the vertices of ``facewash/data/canonical_face_model.obj``, in that order). The loops were
chosen on the canonical model's triangulation: cutting that triangulation along all the loops
below splits the face inside the face oval into exactly 16 anatomical regions plus 5 keep-out
holes (eye openings, mouth opening, nostrils), with every triangle in exactly one of them
(``tests/test_regions_definitions.py`` checks this). Regions that enclose a hole (orbital,
labial, nasal) are given by their outer loop; the hole is subtracted (its loop is in
``KEEPOUT_LOOPS``). Ears are outside the face oval and belong to no region.

Sides: "left" and "right" are the **person's** left and right. On the canonical model the person
looks along +z with +y up, so +x is the person's left (landmark 263, the outer corner of the
person's left eye, has x = +4.45 cm; landmark 33, MediaPipe's "right eye" outer corner, has
x = -4.45 cm). In a frontal photo the person's left appears on the image's right. The left loops
are exact mirror images (x -> -x) of the right ones.

Outer loops run counter-clockwise as seen from the front of the face (the canonical mesh's
triangle orientation, outward normal towards the viewer).
"""

from __future__ import annotations

__all__ = [
    "ANATOMICAL_NAMES",
    "SIDED_ANATOMICAL",
    "UNSIDED_ANATOMICAL",
    "REGION_LOOPS",
    "KEEPOUT_LOOPS",
    "CLEANING_NAMES",
    "CLEANING_MEMBERS",
    "split_key",
]

#: Anatomical regions without a side.
UNSIDED_ANATOMICAL: tuple[str, ...] = ("forehead", "nasal", "labial", "mental")
#: Anatomical regions that come as a left/right pair.
SIDED_ANATOMICAL: tuple[str, ...] = (
    "orbital",
    "temporal",
    "zygomatic",
    "infraorbital",
    "buccal",
    "mandibular",
)

#: The 16 anatomical regions: key -> closed loop of landmark indices (outer boundary).
REGION_LOOPS: dict[str, tuple[int, ...]] = {
    # Forehead: hairline (face-oval top 54..10..284) down to the upper eyebrow lines and the
    # glabella (107-55-193-168 and mirror); laterally bounded by the temporal lines 54-68-70.
    "forehead": (
        332,
        297,
        338,
        10,
        109,
        67,
        103,
        54,
        68,
        70,
        63,
        105,
        66,
        107,
        55,
        193,
        168,
        417,
        285,
        336,
        296,
        334,
        293,
        300,
        298,
        284,
    ),
    # Nose: from the nasion (168) down both side walls (193-245-188-114-217-198-209) to the alar
    # creases (129-98) and the subnasale (2); the nostrils are holes.
    "nasal": (
        326,
        327,
        358,
        429,
        420,
        437,
        343,
        412,
        465,
        417,
        168,
        193,
        245,
        188,
        114,
        217,
        198,
        209,
        129,
        98,
        97,
        2,
    ),
    # Lips and perioral skin: from the subnasale and nasolabial lines (98-165-92-186-57) around
    # the mouth to the labiomental line (43-106-182-83-18); the mouth opening is a hole.
    "labial": (
        410,
        322,
        391,
        327,
        326,
        2,
        97,
        98,
        165,
        92,
        186,
        57,
        43,
        106,
        182,
        83,
        18,
        313,
        406,
        335,
        273,
        287,
    ),
    # Chin: below the labiomental line down to the chin contour (149..152..378), between the
    # mandibular regions (43-202-211-170-149).
    "mental": (
        152,
        377,
        400,
        378,
        395,
        431,
        422,
        273,
        335,
        406,
        313,
        18,
        83,
        182,
        106,
        43,
        202,
        211,
        170,
        149,
        176,
        148,
    ),
    # Person's left. Orbit: upper eyebrow line (70-63-105-66-107) to the infraorbital margin
    # (245-128-121-120-119-118-117-111-35), lateral orbital rim 35-124-70; the eye opening is a
    # hole. (mirror of the right one)
    "left_orbital": (
        350,
        349,
        348,
        347,
        346,
        340,
        265,
        353,
        300,
        293,
        334,
        296,
        336,
        285,
        417,
        465,
        357,
    ),
    # Person's right. Orbit: upper eyebrow line (70-63-105-66-107) to the infraorbital margin
    # (245-128-121-120-119-118-117-111-35), lateral orbital rim 35-124-70; the eye opening is a
    # hole.
    "right_orbital": (
        120,
        121,
        128,
        245,
        193,
        55,
        107,
        66,
        105,
        63,
        70,
        124,
        35,
        111,
        117,
        118,
        119,
    ),
    # Person's left. Temple: face contour 54-21-162-127, lateral of the orbit and forehead, down
    # to the 35-143-34-127 line (upper zygomatic arch). (mirror of the right one)
    "left_temporal": (356, 389, 251, 284, 298, 300, 353, 265, 372, 264),
    # Person's right. Temple: face contour 54-21-162-127, lateral of the orbit and forehead,
    # down to the 35-143-34-127 line (upper zygomatic arch).
    "right_temporal": (127, 34, 143, 35, 124, 70, 68, 54, 21, 162),
    # Person's left. Cheekbone: below the temple (35-143-34-127), face contour 127-234-93, above
    # the 93-137-123-50 line, lateral of the 118-50 line. (mirror of the right one)
    "left_zygomatic": (264, 372, 265, 340, 346, 347, 280, 352, 366, 323, 454, 356),
    # Person's right. Cheekbone: below the temple (35-143-34-127), face contour 127-234-93,
    # above the 93-137-123-50 line, lateral of the 118-50 line.
    "right_zygomatic": (143, 34, 127, 234, 93, 137, 123, 50, 118, 117, 111, 35),
    # Person's left. Below the orbit, beside the nose: infraorbital margin, nose side wall, the
    # 50-205-206-165 line and the nasolabial top 165-98. (mirror of the right one)
    "left_infraorbital": (
        350,
        357,
        465,
        412,
        343,
        437,
        420,
        429,
        358,
        327,
        391,
        426,
        425,
        280,
        347,
        348,
        349,
    ),
    # Person's right. Below the orbit, beside the nose: infraorbital margin, nose side wall, the
    # 50-205-206-165 line and the nasolabial top 165-98.
    "right_infraorbital": (
        128,
        121,
        120,
        119,
        118,
        50,
        205,
        206,
        165,
        98,
        129,
        209,
        198,
        217,
        114,
        188,
        245,
    ),
    # Person's left. Cheek: below the zygomatic/infraorbital regions, lateral of the nasolabial
    # line 165-92-186-57-43, above the 202-212-214-192-215-177-132 line. (mirror of the right
    # one)
    "left_buccal": (
        280,
        425,
        426,
        391,
        322,
        410,
        287,
        273,
        422,
        432,
        434,
        416,
        435,
        401,
        361,
        323,
        366,
        352,
    ),
    # Person's right. Cheek: below the zygomatic/infraorbital regions, lateral of the nasolabial
    # line 165-92-186-57-43, above the 202-212-214-192-215-177-132 line.
    "right_buccal": (
        205,
        50,
        123,
        137,
        93,
        132,
        177,
        215,
        192,
        214,
        212,
        202,
        43,
        57,
        186,
        92,
        165,
        206,
    ),
    # Person's left. Jaw: along the lower face contour 132-58-172-136-150-149, below the buccal
    # region, lateral of the chin (202-211-170-149). (mirror of the right one)
    "left_mandibular": (434, 432, 422, 431, 395, 378, 379, 365, 397, 288, 361, 401, 435, 416),
    # Person's right. Jaw: along the lower face contour 132-58-172-136-150-149, below the buccal
    # region, lateral of the chin (202-211-170-149).
    "right_mandibular": (212, 214, 192, 215, 177, 132, 58, 172, 136, 150, 149, 170, 211, 202),
}

#: The keep-out holes (never part of a region; the planner must keep the brush out of them).
KEEPOUT_LOOPS: dict[str, tuple[int, ...]] = {
    # Eye opening (lid margins) of the person's left eye.
    "left_eye": (398, 362, 382, 381, 380, 374, 373, 390, 249, 263, 466, 388, 387, 386, 385, 384),
    # Eye opening of the person's right eye.
    "right_eye": (155, 133, 173, 157, 158, 159, 160, 161, 246, 33, 7, 163, 144, 145, 153, 154),
    # Mouth opening (inner lip contour).
    "mouth": (
        308,
        415,
        310,
        311,
        312,
        13,
        82,
        81,
        80,
        191,
        78,
        95,
        88,
        178,
        87,
        14,
        317,
        402,
        318,
        324,
    ),
    # The person's left nostril on the nose underside.
    "left_nostril": (392, 438, 459, 458, 250, 328, 305),
    # The person's right nostril.
    "right_nostril": (218, 166, 75, 99, 20, 238, 239),
}

#: The 16 anatomical keys in a fixed order.
ANATOMICAL_NAMES: tuple[str, ...] = tuple(REGION_LOOPS)

#: The 9 cleaning regions: key -> the anatomical parts it is made of. "medial_" / "lateral_"
#: parts are the halves of a zygomatic or buccal region split by how far their surface turns
#: away from the face's frontal axis (see facewash.regions.merge).
CLEANING_MEMBERS: dict[str, tuple[str, ...]] = {
    "forehead": ("forehead",),
    "nasal": ("nasal",),
    "labial_mental": ("labial", "mental"),
    "left_orbital": ("left_orbital",),
    "right_orbital": ("right_orbital",),
    "left_infraorbital": ("left_infraorbital", "medial_left_zygomatic", "medial_left_buccal"),
    "right_infraorbital": ("right_infraorbital", "medial_right_zygomatic", "medial_right_buccal"),
    "left_lateral": (
        "left_temporal",
        "lateral_left_zygomatic",
        "left_mandibular",
        "lateral_left_buccal",
    ),
    "right_lateral": (
        "right_temporal",
        "lateral_right_zygomatic",
        "right_mandibular",
        "lateral_right_buccal",
    ),
}
CLEANING_NAMES: tuple[str, ...] = tuple(CLEANING_MEMBERS)


def split_key(key: str) -> tuple[str, str | None]:
    """Split a region key into (name, side): ``"left_orbital"`` -> ``("orbital", "left")``,
    ``"forehead"`` -> ``("forehead", None)``."""
    for side in ("left", "right"):
        if key.startswith(side + "_"):
            return key[len(side) + 1 :], side
    return key, None
