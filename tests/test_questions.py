import torch

from it2p_lite import data as D
from it2p_lite.questions import QuestionGenerationNet, rank_questions
from it2p_lite.training.tasks import question_examples
from it2p_lite.vocabulary import PAPER


def test_question_net_shapes_follow_fig4():
    torch.manual_seed(0)
    net = QuestionGenerationNet().eval()
    convs = [m for m in net.cnn if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [16, 32, 64] and convs[0].in_channels == 4
    assert net.f3.out_features == net.encoder.hidden == 256
    v = net(torch.rand(3, 64, 64), torch.rand(3, 3, 64, 64), torch.randn(3, 6, 50),
            torch.tensor([6, 4, 2]))
    assert v.shape == (3, 15)
    ranked = rank_questions(v[0])
    assert sorted(ranked) == sorted(D.QUESTIONS) and ranked[0] == D.QUESTIONS[int(v[0].argmax())]


def test_mirrored_labels_are_consistent_with_mirrored_words():
    from it2p_lite.language import mirror_command
    from it2p_lite.vocabulary import QUESTION_WORDS
    for h, v in ((True, False), (False, True), (True, True)):
        for q in D.QUESTIONS:
            words = " ".join(QUESTION_WORDS[q])
            mirrored = " ".join(QUESTION_WORDS[PAPER.mirror(q, h, v)])
            assert mirror_command(words, h, v) == mirrored, q


def test_question_examples_count_the_papers_pairs(dataset):
    ex = question_examples(dataset, range(D.N_IMAGES))
    assert sum(len(labels) for _, _, labels in ex) == 7119 + 1394
