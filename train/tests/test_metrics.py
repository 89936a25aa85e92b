import unittest

import numpy as np

from train import metrics


class OrderSwaps(unittest.TestCase):
    def setUp(self):
        self.truth = np.array([[0.1, 0.1, 0.5, 0.1, 0.5, 0.5, 0.1, 0.5]] * 2)

    def test_a_quad_numbered_from_another_corner_is_a_swap_and_set_apart(self):
        pred = self.truth.copy()
        pred[0] = np.roll(self.truth[0].reshape(4, 2), -1, axis=0).reshape(8)  # TR first
        pred[1, 2] += 0.01  # TR 3.2 px off in x: localisation error, not a swap
        s = metrics.summary(pred, self.truth)
        self.assertEqual(s["order_swaps"], 1)
        self.assertGreater(s["max_mae"], 0.1)
        # Only the in-order image counts: TR's x error 0.01, averaged with its y.
        self.assertAlmostEqual(s["max_mae_in_order"], 0.005)
        self.assertIn("order swaps 1", metrics.format_summary(s))

    def test_exact_predictions_have_no_swaps(self):
        s = metrics.summary(self.truth, self.truth)
        self.assertEqual((s["order_swaps"], s["near_ties"]), (0, 0))
        self.assertEqual(s["max_mae_in_order"], s["max_mae"])

    def test_all_swapped_has_no_in_order_max(self):
        pred = np.roll(self.truth.reshape(2, 4, 2), -2, axis=1).reshape(2, 8)
        s = metrics.summary(pred, self.truth)
        self.assertEqual(s["order_swaps"], 2)
        self.assertIsNone(s["max_mae_in_order"])
        self.assertIn("max without them n/a", metrics.format_summary(s))

    def test_near_tie_is_the_two_smallest_u_plus_v_within_2px(self):
        # A diamond in 320x180: top corner at (160, 36) px, u+v = 196; the
        # left corner at v = 90 px is placed so that its u+v is 197.
        top, right, bottom = (0.5, 0.2), (0.8, 0.5), (0.5, 0.8)
        lv = 0.5
        lu = (160 + 36 + 1 - lv * 180) / 320
        diamond = np.array([[*top, *right, *bottom, lu, lv]])
        self.assertAlmostEqual(float(metrics.order_margin_px(diamond)[0]), 1.0)
        self.assertEqual(metrics.summary(diamond, diamond)["near_ties"], 1)


if __name__ == "__main__":
    unittest.main()


class EmptyFrames(unittest.TestCase):
    """Frames without a tea bag: all-NaN labels are read, skipped by the
    error summary, and trained towards flat heatmaps."""

    def test_nan_labels_are_empty_frames_and_partial_nan_is_an_error(self):
        import os
        import tempfile

        from train import data

        with tempfile.TemporaryDirectory() as d:
            with open(os.path.join(d, "labels.csv"), "w") as f:
                f.write("file,x1,y1,x2,y2,x3,y3,x4,y4\n")
                f.write("a.png," + ",".join(["0.5"] * 8) + "\n")
                f.write("b.png," + ",".join(["nan"] * 8) + "\n")
            lab = data.read_labels(d)
            self.assertEqual(list(data.has_bag(np.stack([lab["a.png"], lab["b.png"]]))), [True, False])
            with open(os.path.join(d, "labels.csv"), "a") as f:
                f.write("c.png," + ",".join(["nan"] + ["0.5"] * 7) + "\n")
            with self.assertRaisesRegex(data.DatasetError, r"labels.csv:4: non-finite"):
                data.read_labels(d)

    def test_empty_frames_pull_heatmaps_flat(self):
        import torch

        from train import fit

        y = torch.full((2, 8), float("nan"))
        y[0] = torch.tensor([0.3, 0.3, 0.7, 0.3, 0.7, 0.7, 0.3, 0.7])
        heat = torch.zeros(2, 4, 9, 16, requires_grad=True)
        with torch.no_grad():
            heat[1, :, 4, 8] = 5.0  # a confident peak on the empty frame
        pred = torch.full((2, 8), 0.5, requires_grad=True)
        loss, l1 = fit.keypoint_loss(pred, heat, y, {"heat_weight": 1e-3})
        self.assertTrue(torch.isfinite(loss))
        self.assertAlmostEqual(float(l1), float((pred[0] - y[0]).abs().mean()), places=6)
        loss.backward()
        # The empty frame's peak is pushed down, its other cells up.
        self.assertGreater(float(heat.grad[1, 0, 4, 8]), 0.0)
        self.assertLess(float(heat.grad[1, 0, 0, 0]), 0.0)
