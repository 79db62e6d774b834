"""BenchMARL 1.5: social_party_v0 as a custom task, trained with MAPPO for a few iterations.

BenchMARL 1.5 needs torchrl < 0.12 (this project's TorchRL example uses 0.15), so it runs
in its own environment; pin torch there, or its torchvision pulls a CUDA build:

    python -m venv .venv-benchmarl
    .venv-benchmarl/bin/pip install torch==2.13.0
    .venv-benchmarl/bin/pip install "benchmarl==1.5.*" torch==2.13.0 -e .
    .venv-benchmarl/bin/python examples/integrations/benchmarl_task.py
"""

from benchmarl.algorithms import MappoConfig
from benchmarl.environments.common import Task
from benchmarl.environments.pettingzoo.common import PettingZooClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig
from torchrl.envs import PettingZooWrapper

from social_party_env import social_party_v0


class SocialPartyClass(PettingZooClass):
    """PettingZoo's task class (its specs fit this env), building our env instead of a PettingZoo one."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        config = dict(self.config)
        return lambda: PettingZooWrapper(
            social_party_v0.parallel_env(pad_agents=True, **config),  # BenchMARL needs fixed agents
            categorical_actions=True, device=device, seed=seed, return_state=True,
        )

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_state(self) -> bool:
        return True

    def has_render(self, env) -> bool:
        return False

    @staticmethod
    def env_name() -> str:
        return "social_party"


class SocialPartyTask(Task):
    STATIC = None
    DYNAMIC = None

    @staticmethod
    def associated_class():
        return SocialPartyClass


if __name__ == "__main__":
    task = SocialPartyTask.STATIC.get_task(config={"scenario": "static", "max_cycles": 50})
    config = ExperimentConfig.get_from_yaml()
    config.max_n_iters = 2
    config.on_policy_collected_frames_per_batch = 500
    config.on_policy_n_minibatch_iters = 1
    config.on_policy_minibatch_size = 250
    config.evaluation = False
    config.loggers = []
    config.checkpoint_at_end = False
    config.train_device = config.sampling_device = "cpu"
    experiment = Experiment(
        task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=config,
    )
    experiment.run()
    print(f"trained {experiment.n_iters_performed} iterations, {experiment.total_frames} frames")
