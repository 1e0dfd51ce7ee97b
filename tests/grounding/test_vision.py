from dataclasses import replace

import numpy as np
import torch

from modeground.domains.nav.demos import scripted_demos
from modeground.domains.nav.domain import augment, nav_train_config
from modeground.domains.nav.generator import generate_task
from modeground.domains.nav.render import TopDownCamera
from modeground.frames import frames_digest
from modeground.grounding.fit import Grounding, fit_grounding, load_segmenter
from modeground.grounding.train import Encoded, Trainer, _FrameTable, train_classifier
from modeground.grounding.vision import ImageClassifierConfig, ImageModeClassifier, spatial_softmax


def test_spatial_softmax_finds_a_lone_bright_cell():
    maps = torch.zeros(1, 2, 8, 8)
    maps[0, 0, 0, 7] = 5.0   # top right
    maps[0, 1, 7, 0] = 5.0   # bottom left
    rows_then_cols = spatial_softmax(maps)[0]
    assert torch.allclose(rows_then_cols, torch.tensor([-1.0, 1.0, 1.0, -1.0]), atol=1e-3)


def test_the_cnn_gives_each_hypothesis_its_logits_and_keeps_one_whole(tmp_path):
    model = ImageModeClassifier(ImageClassifierConfig((32, 32, 3), num_modes=4, heads=3), seed=1)
    images = np.random.default_rng(0).integers(0, 256, (2, 5, 32, 32, 3), dtype=np.uint8)
    model.set_normalization(images.reshape(-1, 32, 32, 3))
    logits = model(torch.from_numpy(images))
    assert logits.shape == (3, 2, 5, 4)
    single = model.keep_head(2)
    assert torch.allclose(single(torch.from_numpy(images))[0], logits[2], atol=1e-5)
    single.save(tmp_path / "m")
    loaded, _ = load_segmenter(tmp_path / "m")
    assert isinstance(loaded, ImageModeClassifier)
    assert np.array_equal(loaded.predict(images), single.predict(images))


def test_training_on_images_writes_its_frames_once_and_moves_the_encoder(tmp_path):
    task = generate_task(3, 0)
    demos = scripted_demos(task, 3, seed=0)
    data, _ = augment(task, demos, 20, 20, seed=0)
    camera = TopDownCamera(task, size=32)
    config = replace(nav_train_config(), epochs=2, race_epochs=1, hypotheses=2, batch_size=20, min_updates=0,
                     image_encoder="end-to-end")
    trainer = Trainer(data, task.spec().feasibility_matrix(), config, tmp_path / "model", camera=camera)
    frames = tmp_path / "model" / "frames.h5"
    assert frames_digest(frames) == data.digest()
    distinct = len(np.unique(data.states[data.mask], axis=0))
    assert len(trainer.data.distinct) == distinct < data.mask.sum()  # each distinct state's image once
    before = [p.detach().clone() for p in trainer.model.encoder.parameters()]
    model = trainer.run()
    assert model.config.heads == 1 and trainer.kept_head in (0, 1)
    assert any(not torch.equal(a, b) for a, b in zip(before, model.encoder.parameters()))
    stamp = frames.stat().st_mtime_ns
    Trainer(data, task.spec().feasibility_matrix(), config, tmp_path / "model", camera=camera)
    assert frames.stat().st_mtime_ns == stamp  # found made, not rewritten
    grounding = Grounding(model, task.spec(), ("x", "y"), ("x", "y"), camera)
    _, _, grid = task.grid(20)
    predicted = grounding.predict(grid)
    assert predicted.shape == (400,) and np.array_equal(predicted, model.predict(camera.render(grid)))
    assert grounding.uncertainty(grid).shape == (400,)


def test_each_view_has_its_own_encoder_and_proprioception_reaches_the_heads(tmp_path):
    config = ImageClassifierConfig((16, 16, 6), num_modes=3, views=2, proprio=2)
    model = ImageModeClassifier(config, seed=0)
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (4, 16, 16, 6), dtype=np.uint8)
    proprio = rng.normal(size=(4, 2)).astype(np.float32)
    model.set_normalization(images, proprio)
    keypoints = model.features(torch.from_numpy(images))  # (4, 2 * 16): view 0's 8 maps, then view 1's
    changed = images.copy()
    changed[..., 3:] = 255 - changed[..., 3:]  # the second view only
    moved = model.features(torch.from_numpy(changed))
    rows = torch.tensor([*range(0, 8), *range(16, 24)])  # view 0's rows, then its columns
    assert torch.equal(keypoints[:, rows], moved[:, rows])
    assert not torch.allclose(keypoints, moved)
    x, p = torch.from_numpy(images), torch.from_numpy(proprio)
    assert not torch.allclose(model(x, p), model(x, p + 1.0))
    model.save(tmp_path / "m")
    loaded, _ = load_segmenter(tmp_path / "m")
    assert loaded.config == config and torch.equal(loaded.proprio_scale, model.proprio_scale)
    assert np.array_equal(loaded.predict(images, proprio), model.predict(images, proprio))


def test_the_first_convolution_keeps_uint8_images_and_gives_conv2d_s_gradients(monkeypatch):
    from torch.nn import functional as F

    from modeground.grounding import vision

    monkeypatch.setattr(vision, "IMAGE_CHUNK", 3)  # several chunks in a batch of 7
    images = torch.from_numpy(np.random.default_rng(0).integers(0, 256, (7, 8, 8, 6), dtype=np.uint8))
    weight = torch.randn(4, 3, 4, 4, requires_grad=True)
    bias = torch.randn(4, requires_grad=True)
    out = vision._ImageConvolution.apply(images, weight, bias, 4, 2)
    expected = F.conv2d(images.permute(0, 3, 1, 2).float(), weight, bias, stride=4, groups=2)
    assert torch.allclose(out, expected, atol=1e-3)
    grad = torch.randn_like(out)
    mine = torch.autograd.grad(out, (weight, bias), grad)
    theirs = torch.autograd.grad(expected, (weight, bias), grad)
    assert all(torch.allclose(a, b, rtol=1e-4, atol=1e-2) for a, b in zip(mine, theirs))


def test_an_end_to_end_cnn_races_at_its_own_epoch_and_a_state_classifier_or_frozen_encoder_at_the_schedule_s(
        tmp_path):
    task = generate_task(3, 0)
    data, _ = augment(task, scripted_demos(task, 3, seed=0), 10, 10, seed=0)
    config = replace(nav_train_config(), epochs=4, race_epochs=1, image_race_epochs=3, hypotheses=2, batch_size=20,
                     min_updates=0, keypoint_updates=5)
    raced = {}
    for name, camera, encoder in (("cnn", TopDownCamera(task, size=32), "end-to-end"),
                                  ("keypoints", TopDownCamera(task, size=32), "keypoints"), ("mlp", None, "keypoints")):
        _, summary = fit_grounding(task.spec(), data, replace(config, image_encoder=encoder), tmp_path / name,
                                   camera=camera)
        raced[name] = [entry["epoch"] for entry in summary["history"] if "race_losses" in entry]
    assert raced == {"cnn": [3], "keypoints": [1], "mlp": [1]}


def _linear_fit_residual(keypoints: torch.Tensor, states: np.ndarray) -> float:
    """The share of the (x, y) variance that a linear map of the keypoints leaves unexplained."""
    a = np.c_[keypoints.detach().numpy(), np.ones(len(states))]
    residual = states - a @ np.linalg.lstsq(a, states, rcond=None)[0]
    return float(residual.var(0).sum() / states.var(0).sum())


def test_keypoint_pretraining_makes_the_keypoints_follow_the_end_effector():
    from modeground.grounding.keypoints import KeypointPretraining, pretrain_keypoints

    task = generate_task(3, 0)
    camera = TopDownCamera(task, size=32)
    (x0, x1), (y0, y1) = task.bounds
    rng = np.random.default_rng(0)
    states = np.stack([rng.uniform(x0, x1, 1500), rng.uniform(y0, y1, 1500)], axis=1).astype(np.float32)
    rendered = camera.render(states)
    images = torch.from_numpy(rendered)
    model = ImageModeClassifier(ImageClassifierConfig(camera.shape, num_modes=3), seed=0)
    model.set_normalization(rendered)
    table = _FrameTable(lambda rows: rendered[rows], camera.proprio(states), torch.device("cpu"))
    before = _linear_fit_residual(model.features(images), states)
    losses = pretrain_keypoints(model, table, KeypointPretraining(updates=150), seed=0)
    after = _linear_fit_residual(model.features(images), states)
    assert losses[-1] < 0.5 * losses[0]
    assert after < 0.5 * before


def test_a_frozen_keypoint_encoder_is_pretrained_once_and_left_alone_by_the_glide_losses(tmp_path):
    task = generate_task(3, 0)
    data, _ = augment(task, scripted_demos(task, 3, seed=0), 10, 10, seed=0)
    camera = TopDownCamera(task, size=32)
    config = replace(nav_train_config(), epochs=1, race_epochs=1, hypotheses=2, batch_size=20, min_updates=0,
                     image_encoder="keypoints", keypoint_updates=20, checkpoint_every=1, frozen_keypoints=2)
    initial = Trainer(data, task.spec().feasibility_matrix(), config, camera=camera).model
    models = {}
    for epochs in (1, 3):
        trainer = Trainer(data, task.spec().feasibility_matrix(), replace(config, epochs=epochs),
                          tmp_path / str(epochs), camera=camera)
        models[epochs] = trainer.run()
        assert [e for e in trainer.history if "keypoint_reconstruction" in e][0]["epoch"] == 0
    one, three = models[1], models[3]
    assert one.config.channels[-1] == 2 and one.keypoint_mean.shape == (4,)
    end_to_end = Trainer(data, task.spec().feasibility_matrix(), replace(config, image_encoder="end-to-end"),
                         camera=camera)
    assert end_to_end.model.config.channels == (8, 8)
    assert all(torch.equal(a, b) for a, b in zip(one.encoder.parameters(), three.encoder.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(initial.encoder.parameters(), one.encoder.parameters()))
    assert not torch.equal(one.weights[0], three.weights[0])
    assert not torch.allclose(three.keypoint_scale, torch.ones_like(three.keypoint_scale))
    resumed = Trainer(data, task.spec().feasibility_matrix(), replace(config, epochs=3), tmp_path / "3", camera=camera)
    again = resumed.run(resume=True)  # finished: read back, not pretrained again
    assert not any("keypoint_reconstruction" in e for e in resumed.history[1:])
    _, _, grid = task.grid(10)
    images = camera.render(grid)
    assert np.array_equal(again.predict(images), three.predict(images))
    three.save(tmp_path / "m")
    loaded, _ = load_segmenter(tmp_path / "m")
    assert loaded.config.channels == (8, 2)
    assert np.array_equal(loaded.predict(images), three.predict(images))


def test_restarts_share_the_keypoint_encoder_that_restart_0_pretrained(tmp_path):
    task = generate_task(3, 0)
    data, _ = augment(task, scripted_demos(task, 3, seed=0), 10, 10, seed=0)
    camera = TopDownCamera(task, size=32)
    config = replace(nav_train_config(), epochs=2, race_epochs=1, hypotheses=2, batch_size=20, min_updates=0,
                     image_encoder="keypoints", keypoint_updates=20, restarts=2)
    train_classifier(data, task.spec().feasibility_matrix(), config, tmp_path, camera=camera)
    restarts = [Trainer(data, task.spec().feasibility_matrix(), replace(config, seed=r, restarts=1),
                        tmp_path / f"restart_{r}", camera=camera) for r in (0, 1)]
    first, second = (trainer.run(resume=True) for trainer in restarts)  # finished: read back
    assert [e for e in restarts[0].history if "keypoint_reconstruction" in e]
    assert {"epoch": 0, "keypoint_encoder": "given"} in restarts[1].history
    assert not any("keypoint_reconstruction" in e for e in restarts[1].history)
    assert all(torch.equal(a, b) for a, b in zip(first.encoder.parameters(), second.encoder.parameters()))
    assert torch.equal(first.keypoint_scale, second.keypoint_scale)
    assert not torch.equal(first.weights[0], second.weights[0])


class _RecordedScenesCamera(TopDownCamera):
    """A camera that, like a simulator's, renders only the states it has recorded."""

    renders_any_state = False


def test_the_initial_mode_prior_sees_images_of_the_whole_box_where_the_camera_renders_any_state():
    task = generate_task(3, 0)
    data, _ = augment(task, scripted_demos(task, 3, seed=0), 10, 10, seed=0)
    config = replace(nav_train_config(), hypotheses=2, batch_size=20, min_updates=0)
    training_images = {}
    for name, camera in (("any", TopDownCamera(task, size=32)), ("recorded", _RecordedScenesCamera(task, size=32))):
        trainer = Trainer(data, task.spec().feasibility_matrix(), config, camera=camera)
        seen = {image.tobytes() for image in trainer.data.distinct[torch.arange(len(trainer.data.distinct))][0].numpy()}
        prior, _ = trainer._prior_points()
        training_images[name] = np.mean([image.tobytes() in seen for image in prior.numpy()])
    assert training_images["recorded"] == 1.0
    assert training_images["any"] < 0.1


def test_a_frozen_encoder_gives_the_perturbations_onsets_the_keypoints_of_their_own_images():
    task = generate_task(3, 0)
    data, _ = augment(task, scripted_demos(task, 3, seed=0), 10, 10, seed=0)
    onsets = np.arange(1, len(data.states)) % 20 + 1  # every replay but the first perturbed from step 1-20
    data = replace(data, perturbations=("",) + ("detour",) * (len(data.states) - 1),
                   perturbed_steps=np.r_[[[0, 0]], np.c_[onsets, onsets + 3]])
    config = replace(nav_train_config(), epochs=1, race_epochs=1, hypotheses=2, batch_size=20, min_updates=0,
                     image_encoder="keypoints", keypoint_updates=5)
    trainer = Trainer(data, task.spec().feasibility_matrix(), config, camera=TopDownCamera(task, size=32))
    images, _ = trainer.data.onsets.inputs
    model = trainer.run()
    assert isinstance(trainer.data.onsets.inputs, Encoded)
    with torch.no_grad():
        assert torch.allclose(trainer.data.onsets.inputs.keypoints, model.features(images), atol=1e-5)


def test_heads_on_principal_components_read_the_keypoints_whitened_and_keep_them_through_a_checkpoint(tmp_path):
    config = ImageClassifierConfig((16, 16, 3), 3, hidden=(8,), heads=2, components=2)
    model = ImageModeClassifier(config, seed=0)
    assert model.weights[0].shape[1] == 2  # the heads' first layer reads 2 components, not 16 keypoints
    position = torch.randn(500, 2, generator=torch.Generator().manual_seed(0))
    copies = position.repeat(1, 8) * torch.linspace(0.5, 2.0, 16) + 0.01 * torch.randn(500, 16)
    model.set_keypoint_normalization(copies)
    components = ((copies - model.keypoint_mean) / model.keypoint_scale) @ model.keypoint_basis
    assert torch.allclose(torch.cov(components.T), torch.eye(2), atol=1e-3)
    fit = torch.linalg.lstsq(torch.cat([components, torch.ones(500, 1)], 1), position).solution
    residual = position - torch.cat([components, torch.ones(500, 1)], 1) @ fit
    assert residual.var() < 1e-3 * position.var()  # the 2 components are the position
    model.save(tmp_path)
    loaded = ImageModeClassifier.load(tmp_path)
    assert torch.equal(loaded.keypoint_basis, model.keypoint_basis)
    assert torch.allclose(loaded.heads(copies[:5]), model.heads(copies[:5]))
    assert ImageModeClassifier(replace(config, components=0)).weights[0].shape[1] == 16


def test_a_frozen_encoder_training_saved_before_the_keypoint_basis_existed_resumes(tmp_path):
    from safetensors.torch import load_file, save_file

    task = generate_task(3, 0)
    data, _ = augment(task, scripted_demos(task, 3, seed=0), 10, 10, seed=0)
    camera = TopDownCamera(task, size=32)
    config = replace(nav_train_config(), epochs=2, race_epochs=1, hypotheses=2, batch_size=20, min_updates=0,
                     keypoint_updates=5, image_restarts=None, keypoint_components=0, image_background=False)
    feasibility = task.spec().feasibility_matrix()
    first = Trainer(data, feasibility, config, tmp_path, camera=camera).run()
    state = tmp_path / "train_state.safetensors"
    later = ("model.keypoint_basis", "model.background", "model.change_scale")
    save_file({k: v for k, v in load_file(str(state)).items() if k not in later}, str(state))  # 0.19.0's
    resumed = Trainer(data, feasibility, config, tmp_path, camera=camera).run(resume=True)
    assert torch.equal(resumed.weights[0], first.weights[0])


def test_change_images_show_what_moved_the_same_over_any_colour_and_are_not_amplified_where_nothing_moved(tmp_path):
    scene = np.zeros((16, 16, 3), np.uint8)
    scene[:, :8], scene[:, 8:] = (31, 119, 180), (237, 237, 237)  # a blue half and a light half
    mover = np.array([20, 20, 20], np.uint8)
    images = []
    for r in range(0, 14, 2):  # a 2 x 2 dark square over every pixel of rows 0-13 once; rows 14-15 never
        for c in range(0, 16, 2):
            image = scene.copy()
            image[r:r + 2, c:c + 2] = mover
            images.append(image)
    images = np.stack(images)
    model = ImageModeClassifier(ImageClassifierConfig((16, 16, 3), 3, hidden=(8,), background=True), seed=0)
    assert model.encoder[0].in_channels == 1  # one change per view, not three colours
    model.set_normalization(images[:20], None, [torch.as_tensor(images[:30]), torch.as_tensor(images[30:])])
    assert torch.equal(model.background, torch.as_tensor(scene).float())
    half = scene.copy()
    half[5, 3] = np.rint(0.5 * scene[5, 3] + 0.5 * mover)  # half covered, over blue
    half[5, 12] = np.rint(0.5 * scene[5, 12] + 0.5 * mover)  # and over the light half
    half[15, 12] = mover  # where nothing moved in training
    change = model.change_images(torch.as_tensor(half[None]))[0, ..., 0]
    assert abs(change[5, 3] - 0.5) < 0.02 and abs(change[5, 12] - 0.5) < 0.02
    plain = (torch.as_tensor(half).float() - model.background).norm(dim=-1)
    assert plain[5, 12] > 1.9 * plain[5, 3]  # the colour image shows the same cover twice as strongly on light
    assert change[15, 12] < 2.5  # over the view's typical change (blue's), not over a tenth of an intensity level
    assert change[0, 0] == 0 and change[5, 4] == 0
    model.save(tmp_path)
    loaded = ImageModeClassifier.load(tmp_path)
    assert torch.equal(loaded.features(torch.as_tensor(images[:4])), model.features(torch.as_tensor(images[:4])))


def test_a_frozen_encoder_on_change_images_is_pretrained_and_trained_from_them(tmp_path):
    task = generate_task(3, 0)
    data, _ = augment(task, scripted_demos(task, 3, seed=0), 10, 10, seed=0)
    camera = TopDownCamera(task, size=32)
    config = replace(nav_train_config(), epochs=2, race_epochs=1, hypotheses=2, batch_size=20, min_updates=0,
                     keypoint_updates=5, image_restarts=None, image_background=True)
    feasibility = task.spec().feasibility_matrix()
    model = Trainer(data, feasibility, config, tmp_path, camera=camera).run()
    assert model.config.background and model.encoder[0].in_channels == 1
    assert torch.equal(model.background, torch.as_tensor(camera.table).float())  # the still scene is the table
    resumed = Trainer(data, feasibility, config, tmp_path, camera=camera).run(resume=True)
    assert torch.equal(resumed.change_scale, model.change_scale) and torch.equal(resumed.weights[0], model.weights[0])
