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
