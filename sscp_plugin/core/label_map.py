"""The one module that owns the label maps (SemanticKITTI by default).

Three label spaces: **raw ids** (``.label`` files, lower 16 bits; 10 = car,
252 = moving-car), **train ids** 0..19 (``learning_map``; 0 is "unlabeled"
for points and "empty" for SSC voxels) and **SSC targets** (train ids, with
every raw class that ``learning_map`` sends to 0 except raw 0 itself as 255,
as ``evaluate_completion.py`` does). :data:`SEMANTIC_KITTI` is the official
``semantic-kitti.yaml``; :meth:`LabelMap.from_yaml` reads any yaml of that
format (SSCBench, custom data). See docs/semantickitti.md.
"""
from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = ['LabelMap', 'SEMANTIC_KITTI', 'IGNORE_INDEX', 'UNKNOWN_RAW']

#: Ignore value of SSC targets and predictions that must not be scored.
IGNORE_INDEX = 255
#: Value of a raw-to-train LUT entry for a raw id the label map does not know.
UNKNOWN_RAW = 254

RAW_LABELS: Dict[int, str] = {
    0: 'unlabeled',
    1: 'outlier',
    10: 'car',
    11: 'bicycle',
    13: 'bus',
    15: 'motorcycle',
    16: 'on-rails',
    18: 'truck',
    20: 'other-vehicle',
    30: 'person',
    31: 'bicyclist',
    32: 'motorcyclist',
    40: 'road',
    44: 'parking',
    48: 'sidewalk',
    49: 'other-ground',
    50: 'building',
    51: 'fence',
    52: 'other-structure',
    60: 'lane-marking',
    70: 'vegetation',
    71: 'trunk',
    72: 'terrain',
    80: 'pole',
    81: 'traffic-sign',
    99: 'other-object',
    252: 'moving-car',
    253: 'moving-bicyclist',
    254: 'moving-person',
    255: 'moving-motorcyclist',
    256: 'moving-on-rails',
    257: 'moving-bus',
    258: 'moving-truck',
    259: 'moving-other-vehicle',
}

LEARNING_MAP: Dict[int, int] = {
    0: 0,
    1: 0,
    10: 1,
    11: 2,
    13: 5,
    15: 3,
    16: 5,
    18: 4,
    20: 5,
    30: 6,
    31: 7,
    32: 8,
    40: 9,
    44: 10,
    48: 11,
    49: 12,
    50: 13,
    51: 14,
    52: 0,
    60: 9,
    70: 15,
    71: 16,
    72: 17,
    80: 18,
    81: 19,
    99: 0,
    252: 1,
    253: 7,
    254: 6,
    255: 8,
    256: 5,
    257: 5,
    258: 4,
    259: 5,
}

LEARNING_MAP_INV: Dict[int, int] = {
    0: 0,
    1: 10,
    2: 11,
    3: 15,
    4: 18,
    5: 20,
    6: 30,
    7: 31,
    8: 32,
    9: 40,
    10: 44,
    11: 48,
    12: 49,
    13: 50,
    14: 51,
    15: 70,
    16: 71,
    17: 72,
    18: 80,
    19: 81,
}

# BGR, keyed by raw id, as in the yaml's ``color_map``.
COLOR_MAP_BGR: Dict[int, Tuple[int, int, int]] = {
    0: (0, 0, 0),
    1: (0, 0, 255),
    10: (245, 150, 100),
    11: (245, 230, 100),
    13: (250, 80, 100),
    15: (150, 60, 30),
    16: (255, 0, 0),
    18: (180, 30, 80),
    20: (255, 0, 0),
    30: (30, 30, 255),
    31: (200, 40, 255),
    32: (90, 30, 150),
    40: (255, 0, 255),
    44: (255, 150, 255),
    48: (75, 0, 75),
    49: (75, 0, 175),
    50: (0, 200, 255),
    51: (50, 120, 255),
    52: (0, 150, 255),
    60: (170, 255, 150),
    70: (0, 175, 0),
    71: (0, 60, 135),
    72: (80, 240, 150),
    80: (150, 240, 255),
    81: (0, 0, 255),
    99: (255, 255, 50),
    252: (245, 150, 100),
    253: (200, 40, 255),
    254: (30, 30, 255),
    255: (90, 30, 150),
    256: (255, 0, 0),
    257: (250, 80, 100),
    258: (180, 30, 80),
    259: (255, 0, 0),
}


@dataclass(frozen=True)
class LabelMap:
    """Raw-id / train-id conversions, class names and palette of a dataset.

    Args:
        raw_labels: ``{raw id: name}``.
        learning_map: ``{raw id: train id}``.
        learning_map_inv: ``{train id: raw id}``.
        color_map_bgr: ``{raw id: (b, g, r)}``.

    Examples:
        >>> SEMANTIC_KITTI.class_names[1], SEMANTIC_KITTI.num_classes
        ('car', 20)
        >>> lm = SEMANTIC_KITTI
        >>> int(lm.raw_to_train(252)), int(lm.train_to_raw(1))
        (1, 10)
    """

    raw_labels: Mapping[int, str]
    learning_map: Mapping[int, int]
    learning_map_inv: Mapping[int, int]
    color_map_bgr: Mapping[int, Tuple[int, int, int]]
    _luts: Dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        ids = sorted(self.learning_map_inv)
        if ids != list(range(len(ids))):
            raise ValueError('learning_map_inv must cover train ids 0..C '
                             f'contiguously, got {ids}')
        bad = [r for r in self.learning_map if not 0 <= r < 2**16]
        if bad:
            raise ValueError(f'raw ids must fit in 16 bits, got {bad}')
        missing = [
            t for t in set(self.learning_map.values())
            if t not in self.learning_map_inv
        ]
        if missing:
            raise ValueError(f'learning_map targets {missing} have no entry '
                             'in learning_map_inv')

    # ------------------------------------------------------------------ #
    @classmethod
    def from_yaml(cls, path: str) -> 'LabelMap':
        """Build a label map from a ``semantic-kitti.yaml``-format file."""
        import yaml
        from mmengine.fileio import get_text
        cfg = yaml.safe_load(get_text(path))
        try:
            return cls(
                raw_labels={
                    int(k): str(v)
                    for k, v in cfg['labels'].items()
                },
                learning_map={
                    int(k): int(v)
                    for k, v in cfg['learning_map'].items()
                },
                learning_map_inv={
                    int(k): int(v)
                    for k, v in cfg['learning_map_inv'].items()
                },
                color_map_bgr={
                    int(k): tuple(int(c) for c in v)
                    for k, v in cfg['color_map'].items()
                })
        except KeyError as e:
            raise ValueError(f'{path}: label config lacks the key {e}') from e

    # ------------------------------------------------------------------ #
    @property
    def num_classes(self) -> int:
        """Number of train ids including 0 (20 for SemanticKITTI)."""
        return len(self.learning_map_inv)

    @property
    def class_names(self) -> List[str]:
        """Train-id class names; index 0 is ``'empty'`` (SSC convention)."""
        names = [
            self.raw_labels[self.learning_map_inv[t]]
            for t in range(self.num_classes)
        ]
        names[0] = 'empty'
        return names

    @property
    def palette(self) -> np.ndarray:
        """(num_classes, 3) uint8 RGB colour of each train id."""
        rgb = [
            self.color_map_bgr[self.learning_map_inv[t]][::-1]
            for t in range(self.num_classes)
        ]
        return np.asarray(rgb, dtype=np.uint8)

    def _lut(self, name: str) -> np.ndarray:
        if name not in self._luts:
            lut = np.full(2**16, UNKNOWN_RAW, dtype=np.uint8)
            for raw, train in self.learning_map.items():
                lut[raw] = train
            if name == 'ssc':
                ignored = [
                    r for r, t in self.learning_map.items()
                    if t == 0 and r != 0
                ]
                lut[ignored] = IGNORE_INDEX
            elif name != 'train':
                raise KeyError(name)
            lut.setflags(write=False)
            self._luts[name] = lut
        return self._luts[name]

    @property
    def raw_to_train_lut(self) -> np.ndarray:
        """(65536,) uint8 LUT raw → train id (``UNKNOWN_RAW`` if unmapped)."""
        return self._lut('train')

    @property
    def raw_to_ssc_lut(self) -> np.ndarray:
        """(65536,) uint8 LUT raw id → SSC target (0 empty, 1..C, 255 =
        ignore)."""
        return self._lut('ssc')

    @property
    def train_to_raw_lut(self) -> np.ndarray:
        """(num_classes,) uint16 LUT train → raw id (``learning_map_inv``)."""
        return np.asarray(
            [self.learning_map_inv[t] for t in range(self.num_classes)],
            dtype=np.uint16)

    # ------------------------------------------------------------------ #
    def _apply(self, lut: np.ndarray, raw: Union[np.ndarray, int],
               source: Optional[str]) -> np.ndarray:
        raw = np.asarray(raw)
        out = lut[raw.astype(np.int64) & 0xFFFF]
        if (out == UNKNOWN_RAW).any():
            bad = np.unique(raw[out == UNKNOWN_RAW] & 0xFFFF)[:10].tolist()
            where = f'{source}: ' if source else ''
            raise ValueError(
                f'{where}raw label ids {bad} are not in the learning_map '
                f'(known ids: {sorted(self.learning_map)}); is this the '
                'right label config for the data?')
        return out

    def raw_to_train(self,
                     raw: Union[np.ndarray, int],
                     source: Optional[str] = None) -> np.ndarray:
        """Map raw ids (upper 16 instance bits are dropped) to train ids.

        Raises:
            ValueError: if a raw id is unknown; ``source`` (a file name) is
                named in the message.
        """
        return self._apply(self.raw_to_train_lut, raw, source)

    def raw_to_ssc(self,
                   raw: Union[np.ndarray, int],
                   source: Optional[str] = None) -> np.ndarray:
        """Map raw ids to SSC targets (official evaluator rule)."""
        return self._apply(self.raw_to_ssc_lut, raw, source)

    def train_to_raw(self, train: Union[np.ndarray, int]) -> np.ndarray:
        """Map train ids 0..C to raw ids (``learning_map_inv``)."""
        train = np.asarray(train)
        if train.size and (train.min() < 0 or train.max() >= self.num_classes):
            raise ValueError(f'train ids must lie in [0, {self.num_classes}), '
                             f'got range [{train.min()}, {train.max()}]')
        return self.train_to_raw_lut[train.astype(np.int64)]

    def __repr__(self) -> str:
        return (f'LabelMap({self.num_classes} train ids, '
                f'{len(self.learning_map)} raw ids)')

    def metainfo(self) -> Dict:
        """Dataset ``metainfo`` dict (``classes``, ``palette``, ...)."""
        return dict(
            classes=tuple(self.class_names),
            palette=[tuple(int(c) for c in p) for p in self.palette],
            ignore_index=IGNORE_INDEX)


SEMANTIC_KITTI = LabelMap(RAW_LABELS, LEARNING_MAP, LEARNING_MAP_INV,
                          COLOR_MAP_BGR)

#: The 19 semantic classes (train ids 1..19), in order.
CLASS_NAMES: Sequence[str] = tuple(SEMANTIC_KITTI.class_names[1:])
