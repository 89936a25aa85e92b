import os
import tempfile
import unittest

import numpy as np
import torch

from train import export, fit, models, onnx_weights


class RecoverFromOnnx(unittest.TestCase):
    """An exported rt model rebuilt by onnx_weights computes what the
    exported graph computes (BatchNorm folded into the convolutions)."""

    def test_round_trip_with_nontrivial_batchnorm(self):
        torch.manual_seed(3)
        net = models.RTNet(8)
        with torch.no_grad():
            for m in net.modules():
                if isinstance(m, torch.nn.BatchNorm2d):
                    m.weight.uniform_(0.5, 1.5)
                    m.bias.uniform_(-0.2, 0.2)
                    m.running_mean.uniform_(-0.3, 0.3)
                    m.running_var.uniform_(0.5, 2.0)
        net.eval()
        with tempfile.TemporaryDirectory() as d:
            ck = os.path.join(d, "best.pt")
            fit.save_ckpt(ck, "rt", {"width": 8}, net)
            onnx_path = os.path.join(d, "m.onnx")
            export.export(ck, onnx_path)
            back = onnx_weights.rt_from_onnx(onnx_path)
        x = torch.randn(2, 3, models.H, models.W)
        with torch.no_grad():
            np.testing.assert_allclose(back(x).numpy(), net(x).numpy(), atol=1e-5)
        # Frozen BatchNorms keep the function when the net is put in training mode.
        back.train()
        onnx_weights.freeze_bn(back)
        with torch.no_grad():
            np.testing.assert_allclose(back(x).numpy(), net(x).numpy(), atol=1e-5)

    def test_not_an_rt_model_is_a_clear_error(self):
        import onnx
        from onnx import TensorProto, helper

        g = helper.make_graph(
            [helper.make_node("Identity", ["image"], ["corners"])],
            "g",
            [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 8])],
            [helper.make_tensor_value_info("corners", TensorProto.FLOAT, [1, 8])],
        )
        with tempfile.TemporaryDirectory() as d:
            p = os.path.join(d, "x.onnx")
            onnx.save(helper.make_model(g), p)
            with self.assertRaisesRegex(ValueError, "not a keypoint model"):
                onnx_weights.rt_from_onnx(p)


if __name__ == "__main__":
    unittest.main()
