"""configs.KINDS held against the controllers' constructors (issue 25 item 5).

The settings each kind accepts are typed by hand in :data:`mpc_muscle.configs.KINDS` (the
cheap checks of a sweep run before any controller is built, so configs imports no controller);
here each list is compared with the constructor's signature, so a keyword added to or renamed in
a controller without the table fails, with the reason for every keyword the table leaves out.
"""

from __future__ import annotations

import inspect

import pytest

import mpc_muscle.controllers as c
from mpc_muscle.configs import KIND_DEFAULT, KINDS, THESIS

#: the class each kind builds (configs.ControllerConfig.build)
CLASSES = {"pi": c.PI, "mrac": c.MRAC, "one-point": c.OneCoincidentMPC, "mpc": c.MPC,
           "ampc": c.AdaptiveMPC, "relay": c.RelayOnOff, "predictive-onoff": c.PredictiveOnOff}
#: constructor parameters that are not settings of a configuration, with the reason
NOT_SETTINGS = {
    "model": "the configuration's model (a catalogue name)",
    "Ts": "the configuration's Ts",
    "rls": "an estimator object (AdaptiveMPC's default RLS is the thesis's), not plain data",
    "compiled": "an implementation choice (compiled kernels or numpy, the same commands)",
    "innovation_gate": "an InnovationGate object, not plain data (MRAC's default)",
}
#: keywords a kind takes through **kwargs, and the class that defines them
FORWARDED = {"ampc": c.MPC}


def _keywords(cls):
    params = inspect.signature(cls.__init__).parameters.values()
    return {p.name for p in params if p.name != "self"
            and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}


def test_every_kind_has_its_class_and_thesis_configuration():
    assert set(CLASSES) == set(KINDS) == set(KIND_DEFAULT)
    for kind, name in KIND_DEFAULT.items():
        assert THESIS[name].kind == kind


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_kind_settings_are_the_constructor_keywords(kind):
    allowed = KINDS[kind][0]
    own = _keywords(CLASSES[kind])
    assert own - allowed <= set(NOT_SETTINGS), (
        f"{kind}: constructor keywords missing from configs.KINDS: "
        f"{sorted(own - allowed - set(NOT_SETTINGS))}")
    assert not allowed & set(NOT_SETTINGS)
    extra = allowed - own
    if extra:
        assert kind in FORWARDED, f"{kind}: configs.KINDS names {sorted(extra)}, which "
        f"{CLASSES[kind].__name__} does not take"
        assert extra <= _keywords(FORWARDED[kind]), sorted(extra - _keywords(FORWARDED[kind]))
    # a model-based kind takes the model first
    assert KINDS[kind][1] == ("model" in own)


@pytest.mark.parametrize("name", sorted(THESIS))
def test_thesis_configurations_build_their_class(name):
    conf = THESIS[name]
    assert isinstance(conf.build(), CLASSES[conf.kind])
