"""uvbrdf.library.published_fits: Ngan et al.'s published Cook-Torrance table."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.errors import UvbrdfError
from uvbrdf.library.published_fits import FILE, find_published_fits, read_published_fits


def test_a_file_without_the_columns_is_one_clear_error(tmp_path):
    p = tmp_path / FILE
    p.write_text("material,m\nnickel,0.1\n")
    with pytest.raises(UvbrdfError, match="no column"):
        read_published_fits(p)
    p.write_text("material,rho_d_r,rho_d_g,rho_d_b,rho_s_r,rho_s_g,rho_s_b,F0,m,flag\n"
                 "nickel,0.1,0.1,x,0.5,0.5,0.5,0.9,0.05,ok\n")
    with pytest.raises(UvbrdfError, match="not a number"):
        read_published_fits(p)


def test_found_in_the_folder_or_its_merl_fits(tmp_path):
    assert find_published_fits(tmp_path) is None
    (tmp_path / "merl_fits").mkdir()
    (tmp_path / "merl_fits" / FILE).write_text("x")
    assert find_published_fits(tmp_path) == tmp_path / "merl_fits" / FILE


@pytest.mark.shared
def test_the_published_table_keeps_only_the_valid_rows(shared_dir):
    path = find_published_fits(shared_dir)
    assert path is not None
    fits = read_published_fits(path)
    assert 60 <= len(fits.names) < 100 and len(set(fits.names)) == len(fits.names)
    assert fits.rho_d.shape == fits.rho_s.shape == (len(fits.names), 3)
    assert np.all(fits.m > 0) and np.all((fits.F0 > 0) & (fits.F0 <= 1))
