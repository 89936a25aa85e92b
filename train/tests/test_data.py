import os
import tempfile
import unittest

import numpy as np
import torch

from train import data
from train.tests.helpers import make_dataset, random_quad


class Permutations(unittest.TestCase):
    def test_flip_permutations_match_the_ordering_rule(self):
        """After a flip, DESIGN.md's permutation gives exactly the order the
        TL,TR,BR,BL rule computes from the flipped points."""
        rng = np.random.default_rng(1)
        for _ in range(200):
            q = random_quad(rng)
            # random rotation about the centre keeps it a convex quad
            a = rng.uniform(-0.6, 0.6)
            c = q.mean(0)
            R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
            px = ((q - c) * [320, 180]) @ R.T
            q = data.order_corners(px / [320, 180] + c).astype(np.float32)
            for h, v in ((True, False), (False, True), (True, True)):
                got = data.flip_labels(q.reshape(8), h, v).reshape(4, 2)
                flipped = q.copy()
                if h:
                    flipped[:, 0] = 1 - flipped[:, 0]
                if v:
                    flipped[:, 1] = 1 - flipped[:, 1]
                want = data.order_corners(flipped)
                np.testing.assert_allclose(got, want, atol=1e-6, err_msg=f"h={h} v={v}")

    def test_axis_aligned_quads_follow_the_design_permutations_exactly(self):
        rng = np.random.default_rng(2)
        for _ in range(100):
            q = random_quad(rng)  # small jitter around an axis-aligned box
            for (h, v), perm in (((True, False), data.PERM_HFLIP), ((False, True), data.PERM_VFLIP), ((True, True), data.PERM_ROT180)):
                got = data.flip_labels(q.reshape(8), h, v).reshape(4, 2)
                f = q.copy()
                if h:
                    f[:, 0] = 1 - f[:, 0]
                if v:
                    f[:, 1] = 1 - f[:, 1]
                np.testing.assert_allclose(got, f[list(perm)], atol=1e-6)

    def test_torch_batch_flips_move_pixels_and_labels_together(self):
        g = torch.Generator().manual_seed(0)
        x = torch.zeros(8, 3, 180, 320)
        y = torch.tensor([[0.1, 0.2, 0.6, 0.2, 0.6, 0.7, 0.1, 0.7]]).repeat(8, 1)
        x[:, :, 36, 32] = 1.0  # a dot at the TL corner (pixel centre 32.5, 36.5)
        xf, yf = data.random_flips(x, y, g)
        for i in range(8):
            iy, ix = np.unravel_index(int(xf[i, 0].argmax()), (180, 320))
            tl = yf[i, :2].numpy() * [320, 180]
            corners = yf[i].reshape(4, 2).numpy() * [320, 180]
            d = np.hypot(corners[:, 0] - (ix + 0.5), corners[:, 1] - (iy + 0.5))
            self.assertLess(d.min(), 1.0, f"dot {ix},{iy} is at no corner of {corners}")
            np.testing.assert_allclose(data.order_corners(yf[i].reshape(4, 2).numpy()), yf[i].reshape(4, 2).numpy(), atol=1e-6)
            del tl


class Reader(unittest.TestCase):
    def test_reads_labels_lists_and_images(self):
        with tempfile.TemporaryDirectory() as d:
            make_dataset(d, n=10)
            ds = data.load(d, "splits/train.txt")
            self.assertEqual(len(ds), 9)
            self.assertEqual(ds.labels.shape, (9, 8))
            imgs = data.images(ds)
            self.assertEqual(imgs.shape, (9, 180, 320, 3))
            self.assertEqual(imgs.dtype, np.uint8)
            again = data.images(ds)  # from the cache
            np.testing.assert_array_equal(np.asarray(imgs), np.asarray(again))
            both = data.load_many(f"{d},{d}", "splits/test.txt")
            self.assertEqual(len(both), 2)

    def test_bad_files_name_the_problem(self):
        with tempfile.TemporaryDirectory() as d:
            make_dataset(d, n=4)
            with open(os.path.join(d, "labels.csv"), "a") as f:
                f.write("images/x.png,0.1,0.2,oops,0,0,0,0,0\n")
            with self.assertRaisesRegex(data.DatasetError, r"labels.csv:6"):
                data.load(d)
            with self.assertRaisesRegex(data.DatasetError, "no such list"):
                data.read_list(d, "splits/nope.txt")
            with self.assertRaisesRegex(data.DatasetError, "no labels.csv"):
                data.load(os.path.join(d, "images"))

    def test_photometric_keeps_range_and_changes_pixels(self):
        g = torch.Generator().manual_seed(0)
        x = torch.full((4, 3, 180, 320), 128.0)
        y = data.photometric(x, g)
        self.assertTrue(bool((y >= 0).all() and (y <= 255).all()))
        self.assertGreater(float((y - x).abs().mean()), 1.0)


if __name__ == "__main__":
    unittest.main()
