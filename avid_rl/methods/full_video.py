"""Full-video ablation: BCO on *translated* human demonstrations (paper §V-A).

The whole human demonstration video, not just its instruction images, is passed through
the human→robot translator (CycleGAN) and BCO clones a policy from it: the inverse model
(trained on random robot data) labels each translated transition with an action. It uses
no stage structure. Data (Table I): demo = human demo images; pretraining = random robot
data (inverse model) + random human data (the translator's other domain, unless the
translator is the identity).
"""

from __future__ import annotations

from collections.abc import Mapping

from avid_rl import keys
from avid_rl.data.storage import FrameDataset
from avid_rl.methods.bco import BCORunner
from avid_rl.methods.common import Translator, require_dataset, translate_frames


class FullVideoRunner(BCORunner):
    """BCO whose demonstrations are ``translate(human_demos)``."""

    name = "full_video"
    needs = ("human_demos", "human_random", "robot_random")
    translated = True
    demo_dataset = "human_demos"

    def demo_frames(self, datasets: Mapping[str, FrameDataset],
                    translator: Translator | None) -> FrameDataset:
        human = require_dataset(datasets, self.demo_dataset, self.name)
        translated = translate_frames(human.frames, translator)
        frames = human.frames.select(keys.EPISODE, keys.STEP, keys.STAGE, keys.INSTRUCTION,
                                     keys.ACTION).to_tensordict()
        frames.set(keys.PIXELS, translated)
        return FrameDataset(frames, dict(human.meta, translated=translator is not None))

    def pretraining_images(self, datasets: Mapping[str, FrameDataset],
                           translator: Translator | None) -> int:
        n = len(datasets["robot_random"])
        if translator is not None and "human_random" in datasets:
            n += len(datasets["human_random"])
        return n
