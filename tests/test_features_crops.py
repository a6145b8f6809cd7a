"""The crop rule: sub-pixel boxes, pyramid levels, border replication outside the frame."""

import numpy as np

from peac.features.crops import Pyramid, level_for, sample_patch, sample_patches


def ramp(h=48, w=64):
    yy, xx = np.mgrid[0:h, 0:w]
    return (xx * 3 + yy).astype(np.uint8)


def test_a_box_of_patch_size_is_the_image_slice():
    img = ramp()
    patch = sample_patch(Pyramid(img), (10, 5, 16, 20), (16, 20))
    np.testing.assert_array_equal(patch, img[5:25, 10:26])


def test_boxes_outside_the_frame_replicate_the_border():
    img = ramp()
    pyr = Pyramid(img)
    left = sample_patch(pyr, (-8, 5, 16, 20), (16, 20))
    np.testing.assert_array_equal(left[:, :8], np.repeat(img[5:25, :1], 8, axis=1))
    np.testing.assert_array_equal(left[:, 8:], img[5:25, :8])
    beyond = sample_patch(pyr, (500, -300, 10, 10), (8, 8))
    assert (beyond == img[0, -1]).all()  # wholly outside: the nearest corner pixel


def test_large_boxes_are_read_from_a_coarser_level():
    assert level_for(30, 60, (32, 64), 5) == 0
    assert level_for(70, 140, (32, 64), 5) == 1
    assert level_for(300, 600, (32, 64), 5) == 3
    assert level_for(300, 600, (32, 64), 2) == 2
    img = np.full((256, 256), 50, np.uint8)
    img[:, 128:] = 200
    patch = sample_patch(Pyramid(img), (0, 0, 256, 256), (8, 8))  # read from level 5, itself 8 x 8
    assert (patch[:, 0] == 50).all() and (patch[:, -1] == 200).all() and (np.diff(patch[0].astype(int)) >= 0).all()


def test_sample_patches_stacks_color_and_grey():
    color = np.dstack([ramp()] * 3)
    boxes = np.array([[0, 0, 10, 10], [5.5, 2.25, 30, 40]])
    assert sample_patches(Pyramid(color), boxes, (8, 16)).shape == (2, 16, 8, 3)
    assert sample_patches(Pyramid(ramp()), boxes, (8, 16)).shape == (2, 16, 8)


def test_color_patches_are_the_patches_of_each_channel_at_every_level():
    rng = np.random.default_rng(0)
    color = rng.integers(0, 256, (120, 160, 3)).astype(np.uint8)
    boxes = np.array([[3.5, 2.0, 20, 40], [-10, 5, 70, 140], [20.25, -3, 150, 100], [0, 0, 160, 120]])
    pyr = Pyramid(color)
    patches = sample_patches(pyr, boxes, (8, 16))
    assert patches.shape == (4, 16, 8, 3) and patches.flags.c_contiguous
    for c in range(3):
        np.testing.assert_array_equal(patches[..., c], sample_patches(Pyramid(color[..., c].copy()), boxes, (8, 16)))
        np.testing.assert_array_equal(pyr.level(2)[..., c], Pyramid(color[..., c].copy()).level(2))
    assert pyr.level(0).shape == color.shape and pyr.level(2).shape == (30, 40, 3)
