import os
import shutil
import tempfile
import unittest

import numpy as np
from PIL import Image

from train import photos


def write(path, w, h, seed):
    rng = np.random.default_rng(seed)
    Image.fromarray(rng.integers(0, 255, (h, w, 3), dtype=np.uint8)).save(path)


class PhotoBank(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.mkdtemp()
        self.src = os.path.join(self.tmp, "src")
        # A wallpaper in two sizes (only the largest is used), a photo, a
        # too-small image and a synthetic one that is skipped by name.
        wp = os.path.join(self.src, "wallpapers", "Dune", "contents", "images")
        os.makedirs(wp)
        write(os.path.join(wp, "640x400.jpg"), 640, 400, 1)
        write(os.path.join(wp, "1280x800.jpg"), 1280, 800, 2)
        write(os.path.join(self.src, "cat.png"), 400, 300, 3)
        write(os.path.join(self.src, "tiny.png"), 100, 80, 4)
        write(os.path.join(self.src, "chessboard_RGB.png"), 400, 400, 5)

    def tearDown(self):
        shutil.rmtree(self.tmp)

    def test_crops_are_square_named_by_content_and_reproducible(self):
        a = os.path.join(self.tmp, "a")
        r = photos.build(a, [self.src], crops=2, seed=7)
        self.assertEqual((r["photos"], r["files"]), (2, 4))
        names = sorted(os.listdir(a))
        self.assertEqual([n.split("-")[0] for n in names], ["Dune", "Dune", "cat", "cat"])
        for n in names:
            self.assertEqual(Image.open(os.path.join(a, n)).size, (photos.SIDE, photos.SIDE))
        # The same photographs elsewhere give the same files, byte for byte.
        moved = os.path.join(self.tmp, "elsewhere")
        shutil.copytree(self.src, moved)
        b = os.path.join(self.tmp, "b")
        photos.build(b, [moved], crops=2, seed=7)
        self.assertEqual(sorted(os.listdir(b)), names)
        for n in names:
            with open(os.path.join(a, n), "rb") as fa, open(os.path.join(b, n), "rb") as fb:
                self.assertEqual(fa.read(), fb.read(), n)

    def test_no_photographs_is_a_clear_error(self):
        empty = os.path.join(self.tmp, "empty")
        os.makedirs(empty)
        with self.assertRaises(SystemExit) as e:
            photos.build(os.path.join(self.tmp, "out"), [empty])
        self.assertIn("no photographs", str(e.exception))


if __name__ == "__main__":
    unittest.main()
