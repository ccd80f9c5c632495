"""Standardizer: fitted on the training fold only, saved and restored with the model."""

import numpy as np
import pytest
import torch

from dyad.features import Standardizer


def test_fit_transform_and_partial_fit_agree():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((1000, 5)) * [1, 10, 100, 0.1, 3] + [5, -3, 0, 2, 1e3]
    s = Standardizer().fit(x)
    z = s.transform(x)
    assert z.dtype == np.float32
    np.testing.assert_allclose(z.mean(0), 0, atol=1e-5)
    np.testing.assert_allclose(z.std(0), 1, atol=1e-5)
    p = Standardizer(chunk_rows=7)
    for part in np.array_split(x, 13):
        p.partial_fit(torch.as_tensor(part))
    np.testing.assert_allclose(p.mean, s.mean, rtol=1e-12)
    np.testing.assert_allclose(p.std, s.std, rtol=1e-10)


def test_uses_only_the_rows_it_is_given():
    train, test = np.zeros((10, 2)) + [1.0, 2.0], np.zeros((10, 2)) + 50.0
    s = Standardizer().fit(train)
    np.testing.assert_allclose(s.mean, [1.0, 2.0])
    assert np.isfinite(s.transform(test)).all()  # constant training column: only centred


def test_state_dict_survives_torch_save_weights_only(tmp_path):
    x = np.random.default_rng(1).standard_normal((50, 209))
    s = Standardizer().fit(x)
    torch.save({"normaliser": s.state_dict()}, tmp_path / "model.pt")
    back = Standardizer.from_state_dict(torch.load(tmp_path / "model.pt", weights_only=True)["normaliser"])
    np.testing.assert_array_equal(back.transform(x), s.transform(x))
    t = torch.as_tensor(x, dtype=torch.float32)
    torch.testing.assert_close(back.transform(t), torch.as_tensor(s.transform(x)))
    np.testing.assert_allclose(back.inverse_transform(back.transform(x)), x, atol=1e-5)


def test_errors():
    with pytest.raises(RuntimeError, match="not fitted"):
        Standardizer().transform(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="non-finite value in row 1"):
        Standardizer().fit(np.array([[0.0], [np.nan]]))
    with pytest.raises(ValueError, match=r"\(N, D\)"):
        Standardizer().fit(np.zeros(3))
