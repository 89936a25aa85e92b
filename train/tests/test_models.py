import os
import tempfile
import types
import unittest

import numpy as np
import torch

from train import data, export, fit, models
from train.tests.helpers import make_dataset

H, W = models.H, models.W


class SoftArgmax(unittest.TestCase):
    def test_peak_cell_centre_and_subcell_mean(self):
        h, w = 45, 80
        heat = torch.full((1, 4, h, w), -1e4)
        heat[0, 0, 10, 20] = 0.0  # a single cell -> its centre
        heat[0, 1, 5, 7] = 0.0
        heat[0, 1, 5, 8] = 0.0  # two equal cells -> the midpoint
        heat[0, 2] = 0.0  # uniform -> image centre
        heat[0, 3, 44, 79] = 0.0
        xy, peak = models.soft_argmax(heat)
        xy = xy[0].numpy()
        np.testing.assert_allclose(xy[0], [(20 + 0.5) / w, (10 + 0.5) / h], atol=1e-6)
        np.testing.assert_allclose(xy[1], [8.0 / w, 5.5 / h], atol=1e-6)
        np.testing.assert_allclose(xy[2], [0.5, 0.5], atol=1e-6)
        np.testing.assert_allclose(xy[3], [79.5 / w, 44.5 / h], atol=1e-6)
        self.assertAlmostEqual(float(peak[0, 0]), 1.0, places=5)

    def test_gradients_flow_to_the_heatmap(self):
        heat = torch.zeros(1, 4, 45, 80, requires_grad=True)
        xy, _ = models.soft_argmax(heat)
        xy.sum().backward()
        self.assertGreater(float(heat.grad.abs().sum()), 0)

    def test_shapes_params_and_macs(self):
        net = models.RTNet(24)
        self.assertEqual(net(torch.zeros(2, 3, 180, 320)).shape, (2, 8))
        self.assertLess(models.count_params(net), 200_000)
        self.assertLess(models.conv_macs(net), 100e6)
        self.assertEqual(models.vgg_feature_shape(), (512, 5, 10))
        vgg = models.VGGRegressor("avg")
        self.assertTrue(all(not p.requires_grad for p in vgg.base.parameters()))
        self.assertIn("features.34.weight", vgg.base.state_dict())

    def test_vgg_weights_load_by_torchvision_names(self):
        src = models.VGG19Base("max")
        with tempfile.TemporaryDirectory() as d:
            p = os.path.join(d, "vgg19.pth")
            sd = {k: v for k, v in src.state_dict().items()}
            sd["classifier.0.weight"] = torch.zeros(2, 2)  # ignored
            torch.save(sd, p)
            dst = models.VGG19Base("avg")
            self.assertEqual(models.load_vgg_weights(dst, p), 32)
            self.assertTrue(torch.equal(dst.features[34].weight, src.features[34].weight))
            torch.save({"features.0.weight": torch.zeros(64, 3, 3, 3)}, p)
            with self.assertRaisesRegex(ValueError, "missing"):
                models.load_vgg_weights(models.VGG19Base("avg"), p)


def fit_args(**kw):
    a = dict(arch="rt", data=None, list="splits/train.txt", epochs=None, steps=8, batch=4, lr=None, lr_schedule=None,
             width=8, weights=None, init=None, no_aug=False, limit=None, max_minutes=None, checkpoint_steps=0, seed=0, threads=2, out=None)
    a.update(kw)
    return types.SimpleNamespace(**a)


class _ViewTable(torch.nn.Module):
    """Stands in for RTExport in FlipEnsemble tests: returns a fixed
    (corners [4,8], scores [4,4]) for the batch of four views, whatever the
    pixels, so the test controls what each view "saw"."""

    def __init__(self, corners, scores):
        super().__init__()
        self.corners = torch.as_tensor(np.asarray(corners, np.float32))
        self.scores = torch.as_tensor(np.asarray(scores, np.float32))

    def forward(self, x):
        assert x.shape[0] == 4
        return self.corners, self.scores


def _views_of(truth):
    """What a perfect network outputs for the four views of FlipEnsemble
    (identity, h-mirror, v-mirror, 180°): the contract's labels of each
    flipped image (data.flip_labels, the augmentation's relabelling)."""
    t = np.asarray(truth, np.float32).reshape(1, 8)
    return np.concatenate([t, data.flip_labels(t, True, False), data.flip_labels(t, False, True), data.flip_labels(t, True, True)])


class FlipEnsembleLogic(unittest.TestCase):
    # An axis-aligned quad, and one rotated ~40° where the first-corner rule
    # picks another corner after a flip (the cyclic alignment must undo it).
    QUADS = [
        [0.30, 0.30, 0.70, 0.32, 0.68, 0.75, 0.31, 0.72],
        data.order_corners(np.array([[0.50, 0.20], [0.66, 0.52], [0.45, 0.80], [0.30, 0.47]], np.float32)).reshape(8),
    ]

    def test_perfect_views_give_the_truth(self):
        for q in self.QUADS:
            views = _views_of(q)
            ens = models.FlipEnsemble(_ViewTable(views, np.full((4, 4), 0.9)))
            c, s = ens(torch.zeros(1, 3, 180, 320))
            np.testing.assert_allclose(c.numpy().reshape(8), np.asarray(q, np.float32), atol=1e-6)
            np.testing.assert_allclose(s.numpy(), np.full((1, 4), 0.9), atol=1e-6)

    def test_median_rejects_one_wrong_view_and_the_score_drops(self):
        q = self.QUADS[0]
        views = _views_of(q)
        noisy = views.copy()
        noisy += np.array([[0.001, -0.001] * 4, [-0.001, 0.0] * 4, [0.0, 0.001] * 4, [0.0, 0.0] * 4], np.float32)
        c, _ = models.FlipEnsemble(_ViewTable(noisy, np.ones((4, 4))))(torch.zeros(1, 3, 180, 320))
        # Median of four per coordinate = mean of the middle two.
        np.testing.assert_allclose(c.numpy().reshape(8), np.asarray(q, np.float32) + np.array([0.0, 0.0] * 4), atol=6e-4)
        bad = views.copy()
        bad[1, 0:2] += 0.2  # the mirrored view put one corner 64 px away
        c, s = models.FlipEnsemble(_ViewTable(bad, np.ones((4, 4))))(torch.zeros(1, 3, 180, 320))
        err_px = np.abs((c.numpy().reshape(4, 2) - np.asarray(q).reshape(4, 2)) * [320, 180])
        self.assertLess(err_px.max(), 1e-3)
        self.assertLess(float(s.min()), 0.01)
        self.assertGreater(float(s.max()), 0.99)


def quad_image(q_px, bg=60.0, fg=200.0, ss=8):
    """A quad (px, TL,TR,BR,BL) filled on a flat background, anti-aliased by
    ss x ss supersampling in the continuous pixel convention; returns the
    model's normalised input [1,3,H,W]."""
    from PIL import Image, ImageDraw

    im = Image.new("L", (W * ss, H * ss), int(bg))
    ImageDraw.Draw(im).polygon([(x * ss, y * ss) for x, y in q_px], fill=int(fg))
    a = np.asarray(im, np.float32).reshape(H, ss, W, ss).mean((1, 3))
    x = (a / 255 - 0.5) / 0.25
    return torch.from_numpy(np.repeat(x[None, None], 3, 1).copy())


class LineRefineLogic(unittest.TestCase):
    def setUp(self):
        # A rotated rectangle, corners off the pixel grid.
        self.q = np.array([[101.3, 52.7], [212.6, 61.2], [205.1, 139.8], [94.4, 129.9]])
        self.x = quad_image(self.q)
        self.rel = torch.from_numpy((self.q / [W, H]).reshape(1, 8).astype(np.float32))

    def test_corners_2px_off_come_back_within_0_15px(self):
        rng = np.random.default_rng(0)
        noisy = self.q + rng.uniform(-2, 2, self.q.shape)
        out = models.LineRefine()(self.x, torch.from_numpy((noisy / [W, H]).reshape(1, 8).astype(np.float32)))
        err = np.abs(out.numpy().reshape(4, 2) * [W, H] - self.q).max()
        self.assertLess(err, 0.15)
        self.assertGreater(np.abs(noisy - self.q).max(), 1.0)

    def test_far_or_flat_corners_keep_the_network_estimate(self):
        far = self.q + [[8.0, 0.0], [0, 0], [0, 0], [0, 0]]  # side search misses the edge
        out = models.LineRefine()(self.x, torch.from_numpy((far / [W, H]).reshape(1, 8).astype(np.float32)))
        got = out.numpy().reshape(4, 2) * [W, H]
        # Corner 1 is not moved by more than the gate either way.
        self.assertLess(np.abs(got[0] - far[0]).max(), 4.0 + 1e-3)
        flat = quad_image(self.q, bg=100, fg=100)  # no edges at all
        out = models.LineRefine()(flat, self.rel)
        np.testing.assert_allclose(out.numpy(), self.rel.numpy(), atol=1e-7)

    def test_order_rule_decides_only_near_a_tie_and_scores_follow(self):
        class Fixed(torch.nn.Module):
            def __init__(self, c, s):
                super().__init__()
                self.c, self.s = c, s

            def forward(self, x):
                return self.c, self.s

        # A diamond whose top corner has u+v 1 px above the left corner's:
        # by the contract the left corner is corner 1.
        top, right, bottom = (160.0, 40.0), (230.0, 95.0), (165.0, 150.0)
        left = (100.0, 160.0 + 40.0 - 100.0 - 1.0)
        q = np.array([top, right, bottom, left])
        x = quad_image(q)
        scores = torch.tensor([[0.1, 0.2, 0.3, 0.4]])
        net_order = torch.from_numpy((q / [W, H]).reshape(1, 8).astype(np.float32))
        c, s = models.Refined(Fixed(net_order, scores), models.LineRefine())(x)
        got = c.numpy().reshape(4, 2) * [W, H]
        np.testing.assert_allclose(got, np.roll(q, 1, axis=0), atol=0.2)
        np.testing.assert_allclose(s.numpy(), [[0.4, 0.1, 0.2, 0.3]])
        # 10 px from a tie the network's order stands.
        q2 = q.copy()
        q2[3, 1] -= 9.0
        x2 = quad_image(q2)
        c2, s2 = models.Refined(Fixed(torch.from_numpy((q2 / [W, H]).reshape(1, 8).astype(np.float32)), scores), models.LineRefine())(x2)
        np.testing.assert_allclose(c2.numpy().reshape(4, 2) * [W, H], q2, atol=0.2)
        np.testing.assert_allclose(s2.numpy(), scores.numpy())


class Training(unittest.TestCase):
    def test_rt_steps_reduce_the_loss(self):
        torch.manual_seed(0)
        with tempfile.TemporaryDirectory() as d:
            make_dataset(d, n=8)
            ds = data.load(d)
            imgs = data.images(ds)
            x = data.normalise(data.to_tensor(imgs), *models.PREPROCESS["rt"])
            y = torch.from_numpy(ds.labels)
            net = models.RTNet(8)
            opt = torch.optim.Adam(net.parameters(), 3e-3)
            losses = []
            for _ in range(25):
                pred, heat, _ = net.forward_all(x)
                loss = torch.nn.functional.l1_loss(pred, y)
                opt.zero_grad()
                (loss + 1e-3 * fit.heat_target_loss(heat, y)).backward()
                opt.step()
                losses.append(loss.item())
            self.assertLess(min(losses[-5:]), 0.8 * losses[0], losses)

    def test_vgg_head_steps_reduce_the_loss(self):
        rng = np.random.default_rng(0)
        feats = (0.05 * rng.standard_normal((40, 512, 5, 10))).astype(np.float16)
        w = rng.standard_normal((512 * 5 * 10, 8)) / 200
        y = (0.5 + feats.reshape(40, -1).astype(np.float64) @ w).astype(np.float32)
        tr, va = fit.split_val(40, 0.1, 0)
        cfg = dict(fit.default_cfg("vgg19-avg"), epochs=20, lr=1e-5, steps=None)
        head, curves = fit.fit_head(feats, y, tr, va, cfg, None, 0)
        self.assertLess(curves[-1][2], curves[0][2])

    def test_lr_schedules(self):
        s = fit.LR(1e-5, "decay", 10000)
        self.assertAlmostEqual(s(2500), 0.95e-5)
        self.assertAlmostEqual(s(5000), 0.95**2 * 1e-5)
        self.assertEqual(fit.LR(1e-5, "constant", 10)(999), 1e-5)


class ExportRoundTrip(unittest.TestCase):
    def test_fit_export_and_onnxruntime_agree(self):
        import onnx
        import onnxruntime as ort

        with tempfile.TemporaryDirectory() as d:
            make_dataset(os.path.join(d, "ds"), n=12)
            run = os.path.join(d, "run")
            res = fit.run_fit(fit_args(data=os.path.join(d, "ds"), out=run))
            self.assertTrue(os.path.exists(os.path.join(run, "curves.csv")))
            self.assertTrue(os.path.exists(os.path.join(run, "curves.png")))
            self.assertIsNotNone(res["val"])
            out = os.path.join(d, "m.onnx")
            r = export.export(run, out, reference=os.path.join(d, "ref"), tta="none", refine="none")
            self.assertLessEqual(max(r["max_abs_diff"].values()), 1e-4)
            m = onnx.load(out)
            meta = {p.key: p.value for p in m.metadata_props}
            self.assertEqual(meta["ibvsd.layout"], "NCHW")
            self.assertEqual(meta["ibvsd.corner_order"], "TL,TR,BR,BL")
            self.assertEqual(len(meta["ibvsd.mean"].split(",")), 3)
            sess = ort.InferenceSession(out, providers=["CPUExecutionProvider"])
            self.assertEqual(sess.get_inputs()[0].shape, [1, 3, 180, 320])
            self.assertEqual([o.name for o in sess.get_outputs()], ["corners", "scores"])
            # Independent check: torch on a random input vs onnxruntime.
            _, net, _ = fit.load_model(os.path.join(run, "best.pt"))
            x = torch.rand(1, 3, 180, 320) * 4 - 2
            with torch.no_grad():
                tc, ts = models.RTExport(net)(x)
            oc, osc = sess.run(None, {"image": x.numpy()})
            np.testing.assert_allclose(oc, tc.numpy(), atol=1e-4)
            np.testing.assert_allclose(osc, ts.numpy(), atol=1e-4)
            self.assertTrue(((osc >= 0) & (osc <= 1)).all())
            self.assertTrue(os.path.exists(os.path.join(d, "ref.png")))
            from train import evaluate

            s, preds, _ = evaluate.evaluate(out, os.path.join(d, "ds"), "splits/test.txt")
            np.testing.assert_allclose(preds, fit.predict_rt(net, data.images(data.load(os.path.join(d, "ds"), "splits/test.txt"))), atol=1e-4)
            self.assertEqual(len(s["mae"]), 4)
            # The flip ensemble in the graph, same contract.
            out4 = os.path.join(d, "m4.onnx")
            r4 = export.export(run, out4, refine="none")
            self.assertLessEqual(max(r4["max_abs_diff"].values()), 1e-4)
            self.assertEqual({p.key: p.value for p in onnx.load(out4).metadata_props}["train.tta"], "flip4")
            sess4 = ort.InferenceSession(out4, providers=["CPUExecutionProvider"])
            self.assertEqual(sess4.get_inputs()[0].shape, [1, 3, 180, 320])
            self.assertEqual([list(o.shape) for o in sess4.get_outputs()], [[1, 8], [1, 4]])
            with torch.no_grad():
                ec, es = models.FlipEnsemble(models.RTExport(net).eval())(x)
            oc4, os4 = sess4.run(None, {"image": x.numpy()})
            np.testing.assert_allclose(oc4, ec.numpy(), atol=1e-4)
            np.testing.assert_allclose(os4, es.numpy(), atol=1e-4)
            # The default export adds the line refinement; torch and
            # onnxruntime agree on a quad image (the export checks its own
            # reference image too).
            outr = os.path.join(d, "mr.onnx")
            rr = export.export(run, outr)
            self.assertLessEqual(max(rr["max_abs_diff"].values()), 1e-4)
            self.assertEqual({p.key: p.value for p in onnx.load(outr).metadata_props}["train.refine"], "lines")
            sessr = ort.InferenceSession(outr, providers=["CPUExecutionProvider"])
            img = data.read_image(os.path.join(d, "ds", "images", "00000.png"))
            xq = torch.from_numpy(((img.astype(np.float32) / 255 - 0.5) / 0.25).transpose(2, 0, 1)[None].copy())
            with torch.no_grad():
                rc, rs = models.Refined(models.FlipEnsemble(models.RTExport(net).eval()), models.LineRefine())(xq)
            ocr, osr = sessr.run(None, {"image": xq.numpy()})
            np.testing.assert_allclose(ocr, rc.numpy(), atol=1e-4)
            np.testing.assert_allclose(osr, rs.numpy(), atol=1e-4)
            with self.assertRaisesRegex(ValueError, "unknown refine"):
                export.export(run, outr, refine="edges")

    def test_kfold_rt_writes_per_fold_results(self):
        from train import kfold

        with tempfile.TemporaryDirectory() as d:
            make_dataset(os.path.join(d, "ds"), n=14)
            a = fit_args(data=os.path.join(d, "ds"), out=os.path.join(d, "kf"), steps=2, folds=7)
            res = kfold.run(a)
            self.assertEqual(len(res["folds"]), 7)
            with open(os.path.join(d, "kf", "kfold.csv")) as f:
                self.assertEqual(len(f.read().strip().splitlines()), 1 + 7 + 1)
            self.assertTrue(os.path.exists(os.path.join(d, "kf", "kfold.png")))


if __name__ == "__main__":
    unittest.main()
