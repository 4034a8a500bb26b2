import dataclasses

import pytest

from lanegraph.config import ModelConfig
from lanegraph.errors import InputError
from lanegraph.models.build import build_model
from lanegraph.models.model_size import LIMITS, check_config_fits_tensors, check_model_size

SMALL = ModelConfig(image_width=160, image_height=96, d_model=32, n_heads=2, ffn_dim=32, n_encoder=1, n_decoder=1,
                    n_queries=4, feature_channels=8)


@pytest.mark.parametrize("field", sorted(LIMITS))
def test_every_size_is_refused_one_above_its_limit_and_taken_at_it(field):
    at = dataclasses.replace(ModelConfig(), **{field: LIMITS[field]})
    if field.startswith("image_"):  # one side at its limit: the other small enough for the pixel limit
        at = dataclasses.replace(at, **{("image_height" if field == "image_width" else "image_width"): 16})
    check_model_size(at)
    limit = LIMITS[field]
    with pytest.raises(InputError, match=rf"^model\.{field}: {limit + 1} is above the limit of {limit}$"):
        check_model_size(dataclasses.replace(at, **{field: LIMITS[field] + 1}))


def test_the_image_area_and_the_bev_resolution_have_limits_of_their_own():
    with pytest.raises(InputError, match="model.image_width × model.image_height: 8192 × 4096 = 33554432 pixels"):
        check_model_size(dataclasses.replace(ModelConfig(), image_width=8192, image_height=4096))
    with pytest.raises(InputError, match="model.bev_resolution_m: 0.01 is below the limit of 0.05 m"):
        check_model_size(dataclasses.replace(ModelConfig(), bev_resolution_m=0.01))
    check_model_size(dataclasses.replace(ModelConfig(), kind="stsu", bev_resolution_m=0.01))  # no BEV grid
    with pytest.raises(InputError, match="model.n_queries"):  # building checks too: a training config as well
        build_model(dataclasses.replace(SMALL, n_queries=10**6))


def test_a_config_fits_exactly_the_tensors_of_its_own_model():
    shapes = {k: tuple(v.shape) for k, v in build_model(SMALL).state_dict().items()}
    check_config_fits_tensors(SMALL, shapes)
    for change in ({"d_model": 64}, {"n_queries": 5}, {"ffn_dim": 64}, {"feature_channels": 16}, {"n_decoder": 2},
                   {"kind": "stsu"}, {"backbone": "mobilenet_v2"}):
        with pytest.raises(InputError, match="^weights do not fit the configured model"):
            check_config_fits_tensors(dataclasses.replace(SMALL, **change), shapes)
    name = next(iter(shapes))
    with pytest.raises(InputError, match=rf"model/{name} is \[1\] in the file, \[.*\] for the config"):
        check_config_fits_tensors(SMALL, dict(shapes, **{name: (1,)}))
    with pytest.raises(InputError, match=r"tensors: 1 unexpected, e.g. model/extra.weight"):
        check_config_fits_tensors(SMALL, dict(shapes, **{"extra.weight": (3,)}))
