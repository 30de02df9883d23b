"""Drucker stability check: the reference model's constants and known unstable sets.

First unstable nominal strains are located by a 0.01 scan and bisection to 1e-6; asserted to 2e-3.
"""

import pytest

from footfe.errors import MaterialError, MaterialStabilityError
from footfe.materials import LinearElastic, Ogden, plantar_tissue, plastazote
from footfe.materials.stability import drucker_check

TOL = 2e-3


def test_plastazote_thesis_set():
    r = plastazote().check_stability(enforce=False)
    f = r.first_unstable
    assert f["uniaxial compression"] is None and f["planar compression"] is None
    assert f["planar tension"] is None and f["equibiaxial tension"] is None and f["volumetric tension"] is None
    assert f["uniaxial tension"] == pytest.approx(0.4075, abs=TOL)
    assert f["equibiaxial compression"] == pytest.approx(-0.1146, abs=TOL)
    assert f["volumetric compression"] == pytest.approx(0.694 - 1.0, abs=TOL)


def test_plastazote_over_the_pad_strain_range_fails_with_mode_and_strain_in_message():
    with pytest.raises(MaterialStabilityError) as exc:
        plastazote().check_stability(strain_range=(-0.7, 0.3), volume_range=(0.3, 1.3))
    msg = str(exc.value)
    assert "equibiaxial compression at nominal strain -0.115" in msg
    assert "volumetric compression at J = 0.694" in msg
    assert "fit the constants" in msg.lower()
    # uniaxial compression alone (the pad's main mode) is fine down to -0.9
    assert plastazote().check_stability(strain_range=(-0.9, 0.0), volume_range=(0.7, 1.0), enforce=False) \
        .first_unstable["uniaxial compression"] is None


def test_plantar_ogden_passes_over_tissue_range_and_fails_only_below_half_volume():
    m = plantar_tissue()
    r = m.check_stability(strain_range=(-0.6, 1.0), volume_range=(0.55, 2.0), enforce=False)
    assert not any(v is not None for k, v in r.first_unstable.items() if not k.startswith("equibiaxial"))
    r = m.check_stability(enforce=False)
    f = r.first_unstable
    assert all(f[k] is None for k in f if "tension" in k)
    assert f["volumetric compression"] == pytest.approx(-0.5, abs=1e-5)  # 2J(2J-1)/D1 = 0 at J = 1/2
    assert f["uniaxial compression"] == pytest.approx(-0.794, abs=TOL)
    assert f["planar compression"] == pytest.approx(-0.641, abs=TOL)
    assert f["equibiaxial compression"] == pytest.approx(-0.397, abs=TOL)
    # nu = 0.49 stiffens the volume and moves the uniaxial limit out
    assert plantar_tissue(0.49).check_stability(enforce=False).first_unstable["uniaxial compression"] \
        == pytest.approx(-0.853, abs=TOL)


def test_plantar_ogden_with_febio_volumetric_term_is_stable_everywhere():
    """FEBio's volumetric term keeps the Kirchhoff mean stress rising with J (slope K J^2), so the
    tissue that ABAQUS's (J-1)^2/D1 makes unstable below half its volume passes every mode."""
    r = plantar_tissue(volumetric="febio").check_stability(strain_range=(-0.95, 1.0), volume_range=(0.02, 2.0),
                                                           enforce=False)
    assert all(v is None for v in r.first_unstable.values()), r.first_unstable


def test_known_unstable_sets_raise():
    # St Venant-Kirchhoff softens in compression
    with pytest.raises(MaterialStabilityError, match=r"uniaxial compression at nominal strain -0\.29"):
        LinearElastic(200.0, 0.3).check_stability(strain_range=(-0.9, 1.0), volume_range=(0.1, 2.0))
    assert LinearElastic(7300.0, 0.3).check_stability().ok  # small-strain default range
    # Ogden term with mu * alpha < 0 dominating at large tension
    bad = Ogden((0.2, -0.02), (2.0, 6.0), (0.1,))
    r = drucker_check(bad, enforce=False)
    assert r.first_unstable["uniaxial tension"] is not None
    with pytest.raises(MaterialStabilityError, match="uniaxial tension at nominal strain"):
        drucker_check(bad)


def test_range_validation():
    with pytest.raises(MaterialError, match="strain_range"):
        plantar_tissue().check_stability(strain_range=(0.1, 1.0))
    with pytest.raises(MaterialError, match="volume_range"):
        plantar_tissue().check_stability(volume_range=(1.1, 2.0))
