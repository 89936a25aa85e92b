"""EfficientNet-Lite keypoint nets: ImageNet weights load offline and by
name, an export is rebuilt exactly from its ONNX file (fine-tuning), and
`fit --resume` goes on from `last.pt`."""

import os
import tempfile
import unittest

import numpy as np
import torch

from train import efflite, export, fit, models, onnx_weights
from train.tests.helpers import make_dataset
from train.tests.test_models import fit_args


class ImageNetWeights(unittest.TestCase):
    def test_lite0_backbone_loads_every_tensor(self):
        net = efflite.EffLiteKP("efflite0")
        n = efflite.load_imagenet(net)
        # 16 blocks (15 with an expansion) x 3 conv+BN pairs, less block 0's
        # expansion, plus the stem: (1 + 15 * 3 + 2) * 6 tensors (conv weight,
        # BN weight/bias/mean/var/count).
        self.assertEqual(n, 288)
        sd = torch.load(efflite.weights_file("efflite0"), map_location="cpu", weights_only=True)
        self.assertTrue(torch.equal(net.blocks[15].dw[0].weight, sd["_blocks.15._depthwise_conv.weight"]))

    def test_wrong_file_is_a_clear_error(self):
        with tempfile.TemporaryDirectory() as d:
            p = os.path.join(d, "w.pth")
            torch.save({"_conv_stem.weight": torch.zeros(8, 3, 3, 3)}, p)
            with self.assertRaisesRegex(ValueError, "_conv_stem.weight has shape"):
                efflite.load_imagenet(efflite.EffLiteKP("efflite0"), p)
            torch.save({"_conv_stem.weight": torch.zeros(32, 3, 3, 3)}, p)
            with self.assertRaisesRegex(ValueError, "no weights for"):
                efflite.load_imagenet(efflite.EffLiteKP("efflite0"), p)

    def test_unknown_variant(self):
        with self.assertRaisesRegex(ValueError, "efflite9"):
            efflite.EffLiteKP("efflite9")


class FineTunableFromOnnx(unittest.TestCase):
    def test_export_rebuilds_exactly(self):
        torch.manual_seed(1)
        net = efflite.EffLiteKP("efflite0", 16)
        efflite.load_imagenet(net)
        net.eval()
        with tempfile.TemporaryDirectory() as d:
            ck = os.path.join(d, "best.pt")
            fit.save_ckpt(ck, "efflite0", {"width": 16}, net)
            p = os.path.join(d, "m.onnx")
            r = export.export(ck, p, tta="none", refine="none")
            self.assertEqual(r["metadata"]["train.width"], "16")
            back, arch, width = onnx_weights.kp_from_onnx(p)
        self.assertEqual((arch, width), ("efflite0", 16))
        x = torch.randn(1, 3, models.H, models.W)
        with torch.no_grad():
            np.testing.assert_allclose(back(x).numpy(), net(x).numpy(), atol=1e-5)


class Resume(unittest.TestCase):
    def test_resume_goes_on_from_last_step(self):
        with tempfile.TemporaryDirectory() as d:
            make_dataset(os.path.join(d, "ds"), n=12)
            run = os.path.join(d, "run")
            a = fit_args(arch="efflite0", data=os.path.join(d, "ds"), out=run, steps=3, width=8, pretrained="imagenet")
            fit.run_fit(a)
            self.assertEqual(torch.load(os.path.join(run, "last.pt"), weights_only=False)["step"], 3)
            a.steps, a.resume = 5, True
            fit.run_fit(a)
            ck = torch.load(os.path.join(run, "last.pt"), weights_only=False)
            self.assertEqual(ck["step"], 5)
            self.assertEqual(ck["cfg"]["pretrained"], "imagenet")


if __name__ == "__main__":
    unittest.main()
