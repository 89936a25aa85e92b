import os
import tempfile
import types
import unittest

import numpy as np
import torch

from train import data, export, fit, models
from train.tests.helpers import make_dataset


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
            r = export.export(run, out, reference=os.path.join(d, "ref"))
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
