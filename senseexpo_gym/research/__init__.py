"""Research tools that make and judge map predictors; nothing here is needed to run the env.

This package generates the local-window training and test sets by driving the env like
any other policy (:mod:`~senseexpo_gym.research.dataset`) and the whole-map test sets
(:mod:`~senseexpo_gym.research.global_maps`). It also trains the networks
(:mod:`~senseexpo_gym.research.training`, with the ResNetPL perceptual loss of
:mod:`~senseexpo_gym.research.resnet_pl`), scores their predictions (PSNR / SSIM / LPIPS / FID
in :mod:`~senseexpo_gym.research.image_metrics`, reliability diagrams, ECE and temperature fitting in
:mod:`~senseexpo_gym.research.calibration`), draws figures (:mod:`~senseexpo_gym.research.figures`)
and provides the ``senseexpo-dataset`` / ``-train`` / ``-eval-predictor`` / ``-calibrate`` CLIs
(:mod:`~senseexpo_gym.research.cli`). It sits on the top floor and may import every other
package, while the runtime package :mod:`senseexpo_gym.predictors` (the interface, the
networks, checkpoints, the shipped weights and their calibrated temperatures) never imports
it. That keeps ``gymnasium.make("SenseExpo-v0")`` free of dataset, training and plotting code.
"""
