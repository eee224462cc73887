# SPDX-License-Identifier: Apache-2.0
"""The tracking VAE of Lombardi et al. 2018, §5.1, in PyTorch: encoder, export to model packages.

Needs PyTorch; the runtime (``hmdtrack``) does not.
"""
