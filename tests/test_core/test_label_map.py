import numpy as np
import pytest
import yaml

from sscp_plugin.core.label_map import IGNORE_INDEX, SEMANTIC_KITTI, LabelMap


def test_matches_official_yaml(real_yaml):
    with open(real_yaml) as f:
        cfg = yaml.safe_load(f)
    assert dict(SEMANTIC_KITTI.raw_labels) == {
        int(k): v
        for k, v in cfg['labels'].items()
    }
    assert dict(SEMANTIC_KITTI.learning_map) == {
        int(k): int(v)
        for k, v in cfg['learning_map'].items()
    }
    assert dict(SEMANTIC_KITTI.learning_map_inv) == {
        int(k): int(v)
        for k, v in cfg['learning_map_inv'].items()
    }
    assert {
        k: tuple(v)
        for k, v in SEMANTIC_KITTI.color_map_bgr.items()
    } == {
        int(k): tuple(v)
        for k, v in cfg['color_map'].items()
    }
    from_yaml = LabelMap.from_yaml(real_yaml)
    assert from_yaml.class_names == SEMANTIC_KITTI.class_names
    np.testing.assert_array_equal(from_yaml.raw_to_ssc_lut,
                                  SEMANTIC_KITTI.raw_to_ssc_lut)


def test_class_names_and_palette():
    names = SEMANTIC_KITTI.class_names
    assert len(names) == 20
    assert names[0] == 'empty' and names[1] == 'car'
    assert names[19] == 'traffic-sign' and names[9] == 'road'
    pal = SEMANTIC_KITTI.palette
    assert pal.shape == (20, 3) and pal.dtype == np.uint8
    # car is BGR (245, 150, 100) in the yaml -> RGB (100, 150, 245)
    assert tuple(pal[1]) == (100, 150, 245)


def test_raw_to_train_and_ssc():
    raw = np.array([0, 1, 10, 252, 52, 99, 40, 60, 81, 259], np.uint32)
    train = SEMANTIC_KITTI.raw_to_train(raw)
    assert train.tolist() == [0, 0, 1, 1, 0, 0, 9, 9, 19, 5]
    ssc = SEMANTIC_KITTI.raw_to_ssc(raw)
    # raw 0 stays empty, the other classes that learning_map sends to 0 are
    # ignored (the official evaluator's rule).
    assert ssc.tolist() == [
        0, IGNORE_INDEX, 1, 1, IGNORE_INDEX, IGNORE_INDEX, 9, 9, 19, 5
    ]


def test_instance_bits_are_dropped():
    raw = np.array([10 | (7 << 16), 40 | (123 << 16)], np.uint32)
    assert SEMANTIC_KITTI.raw_to_train(raw).tolist() == [1, 9]


def test_unknown_raw_id_names_source():
    with pytest.raises(ValueError, match=r'foo\.label.*\[7\]'):
        SEMANTIC_KITTI.raw_to_train(np.array([10, 7]), source='foo.label')


def test_train_to_raw_roundtrip():
    train = np.arange(20)
    raw = SEMANTIC_KITTI.train_to_raw(train)
    assert raw.dtype == np.uint16
    assert SEMANTIC_KITTI.raw_to_train(raw).tolist() == train.tolist()
    with pytest.raises(ValueError):
        SEMANTIC_KITTI.train_to_raw(np.array([20]))
