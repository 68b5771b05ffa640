"""The generator's 4 x 4 float32 inverse against compiled Eigen 3.4.

The official tool inverts its float poses with Eigen's vectorized 4 x 4
inverse. The expected bits below were printed by a 10-line C++ program
(``Eigen::Matrix4f::inverse()``, Eigen 3.4.0, g++ 12 -O3, x86-64 SSE, Debian
12) -- not by the code under test -- for two velodyne-frame poses and the
``Tr`` of the real sample's sequence 02 and a random matrix (inputs and
outputs as float hex, row-major).
"""
import numpy as np
import pytest

from sscp_plugin.ssc_labels.generator import _inv_f32

EIGEN_CASES = [
    ([
        '0x1.0000020000000p+0', '0x0.0p+0', '0x1.8000000000000p-30',
        '0x0.0p+0', '0x0.0p+0', '0x1.0000020000000p+0',
        '0x1.8930000000000p-30', '0x1.0000000000000p-30',
        '0x1.0000000000000p-31', '-0x1.7560000000000p-30',
        '0x1.0000020000000p+0', '-0x1.0000000000000p-27', '0x0.0p+0',
        '0x0.0p+0', '0x0.0p+0', '0x1.0000000000000p+0'
    ], [
        '0x1.fffffcp-1', '-0x1.1807fap-59', '-0x1.7ffffap-30',
        '-0x1.7ffffap-57', '0x1.892ff6p-61', '0x1.fffffcp-1',
        '-0x1.892ffap-30', '-0x1.fffffcp-31', '-0x1.fffff8p-32',
        '0x1.755ffap-30', '0x1.fffffcp-1', '0x1.fffffcp-28', '-0x0p+0',
        '0x0p+0', '-0x0p+0', '0x1p+0'
    ]),
    ([
        '0x1.fff48a0000000p-1', '-0x1.a5b7b20000000p-7',
        '0x1.ae39a00000000p-9', '0x1.b2d5800000000p+3', '0x1.a63b800000000p-7',
        '0x1.fff3a60000000p-1', '-0x1.3b279c0000000p-8',
        '0x1.5287800000000p-4', '-0x1.a612f80000000p-9',
        '0x1.3de6360000000p-8', '0x1.fffdc40000000p-1', '0x1.c1e4c60000000p-4',
        '0x0.0p+0', '0x0.0p+0', '0x0.0p+0', '0x1.0000000000000p+0'
    ], [
        '0x1.fff458p-1', '0x1.a63b5p-7', '-0x1.a6127cp-9', '-0x1.b2d16cp+3',
        '-0x1.a5b7a8p-7', '0x1.fff39p-1', '0x1.3de61p-8', '0x1.77a318p-4',
        '0x1.ae39fep-9', '-0x1.3b27b8p-8', '0x1.fffdccp-1', '-0x1.3b79aep-3',
        '-0x0p+0', '-0x0p+0', '-0x0p+0', '0x1p+0'
    ]),
    ([
        '0x1.c0748a0000000p-12', '-0x1.fffbb60000000p-1',
        '-0x1.08e9a20000000p-7', '-0x1.88b61a0000000p-7',
        '-0x1.d88e3e0000000p-8', '0x1.08ce020000000p-7',
        '-0x1.fff84e0000000p-1', '-0x1.bab1c60000000p-5',
        '0x1.fffc940000000p-1', '0x1.fd8dd40000000p-12',
        '-0x1.d850480000000p-8', '-0x1.2b35a80000000p-2', '0x0.0p+0',
        '0x0.0p+0', '0x0.0p+0', '0x1.0000000000000p+0'
    ], [
        '0x1.c07454p-12', '-0x1.d88e42p-8', '0x1.fffc98p-1', '0x1.2acedcp-2',
        '-0x1.fffbb6p-1', '0x1.08ce02p-7', '0x1.fd8e0ep-12', '-0x1.75bc52p-7',
        '-0x1.08e9a2p-7', '-0x1.fff854p-1', '-0x1.d8505p-8', '-0x1.ccb69cp-5',
        '0x0p+0', '0x0p+0', '-0x0p+0', '0x1p+0'
    ]),
    ([
        '0x1.427a320000000p-10', '0x1.31ea5a0000000p-2',
        '-0x1.18b7980000000p-2', '-0x1.c7fba80000000p-1',
        '-0x1.d195380000000p-2', '-0x1.fbb9180000000p-1',
        '0x1.ecb2460000000p-5', '0x1.5718580000000p+0',
        '-0x1.f804fc0000000p-2', '-0x1.3daee20000000p-1',
        '0x1.f599280000000p-2', '0x1.6d73ca0000000p-2', '0x1.afc6da0000000p-4',
        '-0x1.dc664e0000000p-1', '-0x1.df430a0000000p-6',
        '0x1.63fec80000000p-1'
    ], [
        '-0x1.35f07cp+0', '-0x1.6c4c38p+0', '-0x1.acdc36p-2', '0x1.683bcep+0',
        '-0x1.8ad7f4p-1', '0x1.2a67cep-2', '-0x1.162446p-1', '-0x1.4548e8p+0',
        '-0x1.874394p+0', '-0x1.75197ap+0', '0x1.5fb248p+0', '0x1.2bdaecp-3',
        '-0x1.d3545p-1', '0x1.16bc1p-1', '-0x1.361cep-1', '-0x1.e09f24p-2'
    ]),
]


def _f32(hexes):
    return np.array([float.fromhex(h) for h in hexes],
                    dtype=np.float32).reshape(4, 4)


@pytest.mark.parametrize('case', range(len(EIGEN_CASES)))
def test_inverse_is_eigen_bit_for_bit(case):
    given, eigen = EIGEN_CASES[case]
    got = _inv_f32(_f32(given))
    want = _f32(eigen)
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


def test_inverse_differs_from_a_rounded_float64_inverse():
    # the reason it exists: the float64 inverse, rounded, is not what the
    # official tool computes (some entries differ in their last bits)
    diffs = 0
    for given, _ in EIGEN_CASES[:2]:
        m = _f32(given)
        rounded = np.linalg.inv(m.astype(np.float64)).astype(np.float32)
        diffs += int((rounded.view(np.uint32)
                      != _inv_f32(m).view(np.uint32)).sum())
        assert np.allclose(_inv_f32(m) @ m, np.eye(4), atol=1e-5)
    assert diffs > 0
