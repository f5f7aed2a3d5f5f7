"""Hand motion priors: the MotionPrior interface, the NeMF-style VAE, baselines (PCA, GMM, none), training, checkpoints."""

from handmotion.prior.base import MotionPrior, load_prior
from handmotion.prior.baselines import GMMPrior, NoPrior, PCAPrior
from handmotion.prior.train import TrainConfig, fit_baselines, train_prior
from handmotion.prior.vae import VAEPrior

__all__ = ["MotionPrior", "load_prior", "VAEPrior", "PCAPrior", "GMMPrior", "NoPrior", "TrainConfig", "train_prior", "fit_baselines"]
