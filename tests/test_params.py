"""Parameters per stage (anatoface.params): metadata-driven validation and help, TOML tables, the flat union."""

from __future__ import annotations

import dataclasses
import warnings

import pytest

from anatoface.errors import InputError
from anatoface.params import (
    STAGES,
    AlignParams,
    CorrespondenceParams,
    FinishParams,
    FitParams,
    FlatParams,
    ReconstructParams,
    RestShapeParams,
    stage_of,
)
from anatoface.paramspec import help_text


def test_every_field_belongs_to_exactly_one_stage_and_the_flat_class_has_them_all():
    names = [f.name for cls in STAGES.values() for f in dataclasses.fields(cls)]
    assert len(names) == len(set(names))
    assert set(names) == {f.name for f in dataclasses.fields(FlatParams)}
    assert all(isinstance(FlatParams(), cls) for cls in STAGES.values())


def test_flat_and_grouped_parameters_round_trip():
    p = ReconstructParams(align=AlignParams(icp=False), spring=FitParams(alpha=2), finish=FinishParams(unfold=False))
    flat = p.flat()
    assert (flat.icp, flat.alpha, flat.unfold, flat.huber_mm) == (False, 2.0, False, CorrespondenceParams().huber_mm)
    assert ReconstructParams.from_flat(flat) == p
    assert ReconstructParams().flat() == FlatParams()
    nested = p.to_dict()
    assert list(nested) == list(STAGES) and nested["align"]["icp"] is False


def test_each_stage_validates_its_own_fields():
    with pytest.raises(InputError, match=r"huber_mm \(--huber-mm\) must be positive"):
        CorrespondenceParams(huber_mm=0)
    with pytest.raises(InputError, match="cannot all be 0"):
        FitParams(spring_stiffness=0, shape_stiffness=0, bending_stiffness=0)
    with pytest.raises(InputError, match=r"identity_modes .* must be an integer in 0\.\.100 \(0 = no identity prior\)"):
        RestShapeParams(identity_modes=101)
    with pytest.raises(InputError, match="ReconstructParams.align should be a AlignParams"):
        ReconstructParams(align=FitParams())


def test_help_comes_from_the_field_metadata_with_its_unit():
    assert help_text(FlatParams, "max_distance_mm").startswith("(mm) ")
    assert help_text(FlatParams, "icp") == "Refine the landmark similarity by robust rigid ICP."
    for f in dataclasses.fields(FlatParams):
        assert f.metadata["help"], f.name
        assert "commit" not in f.metadata["help"] and "2026" not in f.metadata["help"]  # no run history
    assert stage_of("slide_iterations") == "finish"


def test_toml_tables_per_stage(tmp_path):
    cfg = tmp_path / "fit.toml"
    cfg.write_text('[align]\nicp = false\n[spring]\nintegrator = "verlet"\n[finish]\nslide_iterations = 0\n')
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # per-stage tables are not deprecated
        p = FlatParams.from_toml(cfg)
    assert (p.icp, p.integrator, p.slide_iterations, p.alpha) == (False, "verlet", 0, 1.0)
    assert ReconstructParams.from_toml(cfg).align.icp is False


def test_toml_flat_files_still_load_with_a_deprecation_warning(tmp_path):
    cfg = tmp_path / "old.toml"
    cfg.write_text("alpha = 2\nicp = false\n")
    with pytest.warns(DeprecationWarning, match="one table per stage|stage's table"):
        p = FlatParams.from_toml(cfg)
    assert (p.alpha, p.icp) == (2.0, False)


@pytest.mark.parametrize("text, words", [
    ("[align]\nalpha = 2\n", ["[align] has no parameter alpha", "it belongs in [spring]"]),
    ("[spring]\nalhpa = 2\n", ["[spring] has no parameter alhpa"]),
    ("[spring]\nalpha = 2\nicp = false\n", ["[spring] has no parameter icp", "[align]"]),
    ("alpha = 2\n[spring]\nbeta = 1\n", ["besides its stage tables", "alpha"]),
    ("align = 3\n", ["'align' should be a table"]),
    ("[spring]\nalpha = -1\n", ["alpha (--alpha) must be positive"]),
])
def test_toml_table_mistakes_are_one_line(tmp_path, text, words):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    with pytest.raises(InputError) as exc:
        FlatParams.from_toml(cfg)
    assert "\n" not in str(exc.value)
    for w in words:
        assert w in str(exc.value)


def test_fit_params_is_the_spring_system_and_the_flat_forms_are_deprecated():
    from anatoface import params
    from anatoface.reconstruct.runner import stage_params

    assert {f.name for f in dataclasses.fields(FitParams)} == {f.name for f in dataclasses.fields(STAGES["spring"])}
    assert not hasattr(FitParams(), "max_distance_mm") and not hasattr(FitParams(), "levels")
    with pytest.warns(DeprecationWarning, match="now called FitParams"):
        assert params.SpringParams is FitParams
    flat = FlatParams(levels="coarse", alpha=2.0, huber_mm=3.0)
    with pytest.warns(DeprecationWarning, match="ReconstructParams"):
        grouped = stage_params(flat)
    assert grouped == flat.grouped() == ReconstructParams.from_flat(flat.to_dict()) and grouped.flat() == flat
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the grouped form and a bare spring system are not deprecated
        assert stage_params(FitParams(alpha=2.0)) == ReconstructParams(spring=FitParams(alpha=2.0))
        assert stage_params(grouped) is grouped and stage_params(None) == ReconstructParams()
    with pytest.raises(InputError, match="FitParams or a ReconstructParams"):
        stage_params(flat.to_dict())


def test_grouped_parameters_are_changed_by_name_in_their_stage():
    p = ReconstructParams().replace(icp=False, fine_feature_scale=0.0, huber_mm=2.0)
    assert (p.align.icp, p.spring.fine_feature_scale, p.correspondence.huber_mm) == (False, 0.0, 2.0)
    assert p.rest_shape == RestShapeParams() and p.finish == FinishParams()
    with pytest.raises(InputError, match="unknown fit parameter: alhpa"):
        ReconstructParams().replace(alhpa=2.0)
    with pytest.raises(InputError, match=r"huber_mm \(--huber-mm\) must be positive"):
        ReconstructParams().replace(huber_mm=0.0)
    assert type(ReconstructParams(spring=FlatParams(alpha=3.0)).spring) is FitParams  # a flat one is cut to its stage
