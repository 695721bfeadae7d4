"""The EMG model file of ``limb stream --emg-model`` and the cohort's ``emg_model`` column
(:mod:`limb.app.emgfile`): either kind, told apart by the artefact's own kind from one read of
the file, never by its name."""

from __future__ import annotations

import numpy as np
import pytest

from limb.errors import ArtefactError


def test_both_kinds_by_their_own_kind_from_one_read(tmp_path, monkeypatch) -> None:
    import limb.artefact
    from limb.ankle.geometry import limb_geometry
    from limb.ankle.paramfile import save_params
    from limb.ankle.params import named_set
    from limb.app.emgfile import load_emg_file
    from limb.emgmodel import EmgModel, load_emg_model
    from limb.model import LimbModel

    params = named_set("table3")
    # the names say the opposite of what the files are
    save_params(tmp_path / "emg_model.json", params, limb_geometry(muscles=params.muscle_names))
    em = EmgModel.default(LimbModel().muscles, ("soleus_r", "vas_med_r"))
    em.save(tmp_path / "ankle_params.json")
    reads: list[object] = []
    real = limb.artefact.load_artefact

    def counted(*args, **kw):  # type: ignore[no-untyped-def]
        reads.append(args[0])
        return real(*args, **kw)

    monkeypatch.setattr(limb.artefact, "load_artefact", counted)
    a = load_emg_file(tmp_path / "emg_model.json")
    assert a.fusion and a.kind == "ankle-params" and a.emg_model is None
    assert a.params == params and a.geometry is not None
    b = load_emg_file(tmp_path / "ankle_params.json")
    assert not b.fusion and b.kind == "emg-model" and b.params is None
    assert b.emg_model is not None and b.emg_model.to_meta() == em.to_meta()
    assert len(reads) == 2  # once per file
    monkeypatch.undo()
    assert load_emg_model(tmp_path / "ankle_params.json").to_meta() == em.to_meta()


def test_foreign_missing_and_non_artefact_files_are_one_line(tmp_path) -> None:
    from limb.app.emgfile import load_emg_file
    from limb.artefact import load_artefact, save_artefact

    save_artefact(tmp_path / "t.npz", "coefficient-table", {}, {"x": np.zeros(3)})
    with pytest.raises(ArtefactError) as e:
        load_emg_file(tmp_path / "t.npz", "manifest column emg_model")
    assert e.value.reason == "mismatch"
    assert str(e.value) == (
        f"manifest column emg_model '{tmp_path / 't.npz'}' holds a 'coefficient-table' "
        "artefact; it takes an ankle parameter file ('ankle-params', written by 'limb ankle "
        "identify') or an emg_model.json ('emg-model', written by 'limb emg calibrate' or "
        "'limb emg from-ankle')")
    assert load_artefact(tmp_path / "t.npz", None).kind == "coefficient-table"
    hint = ("give an ankle parameter file ('ankle-params', written by 'limb ankle identify') "
            "or an emg_model.json ('emg-model', written by 'limb emg calibrate' or 'limb emg "
            "from-ankle')")
    with pytest.raises(ArtefactError) as e:
        load_emg_file(tmp_path / "none.json")
    assert str(e.value) == f"artefact '{tmp_path / 'none.json'}' is missing; {hint}"
    (tmp_path / "plain.json").write_text('{"header": {"format": "other"}, "arrays": {}}')
    with pytest.raises(ArtefactError) as e:
        load_emg_file(tmp_path / "plain.json")
    assert str(e.value) == (f"artefact '{tmp_path / 'plain.json'}' is not a limb artefact "
                            f"(format \"other\"); {hint}")


def test_the_loaders_refuse_an_artefact_of_the_other_kind(tmp_path) -> None:
    from limb.ankle.paramfile import params_from_artefact
    from limb.artefact import load_artefact
    from limb.emgmodel import EmgModel, emg_model_from_artefact
    from limb.model import LimbModel

    EmgModel.default(LimbModel().muscles, ("soleus_r",)).save(tmp_path / "m.json")
    art = load_artefact(tmp_path / "m.json", None)
    with pytest.raises(ArtefactError, match="holds a 'emg-model' artefact, not 'ankle-params'"):
        params_from_artefact(art, tmp_path / "m.json")
    assert emg_model_from_artefact(art, tmp_path / "m.json").muscles == ("soleus_r",)
