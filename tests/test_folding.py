"""The FoldingNet head's split first layers against the plain concatenation."""

import torch

from vmfcontact.nn.folding import FoldingHead


def test_folding_split_matches_reference_values_and_gradients(generator):
    torch.manual_seed(0)
    head = FoldingHead(in_dim=24, grid_size=4, hidden_dim=16, radius=0.02)
    feats = torch.randn(2, 11, 24, generator=generator, requires_grad=True)
    contacts = torch.randn(2, 11, 3, generator=generator)
    got = head(feats, contacts)
    want = head.forward_reference(feats, contacts)
    assert got.shape == (2, 11, 16, 3)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-7)
    assert float((got - contacts.unsqueeze(2)).abs().max()) > 1e-4  # the patch is not just the contact
    w = torch.randn(got.shape, generator=generator)
    g_got = torch.autograd.grad((got * w).sum(), [feats, *head.parameters()])
    g_want = torch.autograd.grad((want * w).sum(), [feats, *head.parameters()])
    for a, b in zip(g_got, g_want):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
