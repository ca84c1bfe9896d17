"""Writes crates/models/tests/fixtures/golden_torch.json: PyTorch's outputs for Beckon's LSTM and
Transformer models with fixed weights, which crates/models/tests/golden.rs loads into burn and
compares (the way burn's own `test_gru_against_pytorch` pins nn.GRU).

Run it in a venv of its own (torch is large and only this script needs it):
    python3 -m venv /tmp/torchvenv && /tmp/torchvenv/bin/pip install torch numpy
    /tmp/torchvenv/bin/python scripts/golden_torch.py

The models mirror crates/models/src/temporal.rs:
- LSTM: nn.LSTM(d_input, d_hidden, batch_first) + nn.Linear(d_hidden, 2) on every frame;
- Transformer: nn.Linear(d_input, d_model) + learnable positions [window, d_model] +
  nn.TransformerEncoderLayer(d_model, n_heads, d_ff, dropout 0, GELU, post-norm, batch_first)
  + nn.LayerNorm(d_model) + nn.Linear(d_model, 2).
Weights come from torch.manual_seed(20261216) and PyTorch's default initialisation (LayerNorms
and positions perturbed, so that swapping two of them changes the output); the input from the
same generator. Every tensor is written flat, row-major, with its shape.
"""

import json
import pathlib

import torch
from torch import nn

OUT = pathlib.Path(__file__).resolve().parent.parent / "crates/models/tests/fixtures/golden_torch.json"


def flat(t):
    return {"shape": list(t.shape), "values": [float(v) for v in t.detach().reshape(-1).tolist()]}


class Lstm(nn.Module):
    def __init__(self, d_input, d_hidden):
        super().__init__()
        self.lstm = nn.LSTM(d_input, d_hidden, batch_first=True)
        self.head = nn.Linear(d_hidden, 2)

    def forward(self, x):
        return self.head(self.lstm(x)[0])


class Transformer(nn.Module):
    def __init__(self, d_input, d_model, n_heads, d_ff, window):
        super().__init__()
        self.embed = nn.Linear(d_input, d_model)
        self.positions = nn.Parameter(torch.randn(window, d_model) * 0.02)
        self.encoder = nn.TransformerEncoderLayer(
            d_model, n_heads, d_ff, dropout=0.0, activation="gelu", batch_first=True, norm_first=False
        )
        self.norm = nn.LayerNorm(d_model)
        self.head = nn.Linear(d_model, 2)

    def forward(self, x):
        h = self.embed(x) + self.positions[: x.shape[1]].unsqueeze(0)
        return self.head(self.norm(self.encoder(h)))


def main():
    torch.manual_seed(20261216)
    batch, window, d_input = 2, 4, 5
    cases = {}
    lstm = Lstm(d_input, 6).eval()
    transformer = Transformer(d_input, 8, 2, 12, window).eval()
    # LayerNorms start at ones / zeros, which would not tell one norm from another: perturb them.
    with torch.no_grad():
        for m in transformer.modules():
            if isinstance(m, nn.LayerNorm):
                m.weight.normal_(1.0, 0.3)
                m.bias.normal_(0.0, 0.3)
        transformer.positions.normal_(0.0, 0.5)
    x = torch.randn(batch, window, d_input)
    with torch.no_grad():
        for name, model, config in [
            ("lstm", lstm, {"arch": "lstm", "d_input": d_input, "d_hidden": 6}),
            ("transformer", transformer, {"arch": "transformer", "d_input": d_input, "d_hidden": 8, "n_heads": 2, "d_ff": 12, "window_len": window}),
        ]:
            logits = model(x)
            cases[name] = {
                "config": config,
                "parameters": {k: flat(v) for k, v in model.state_dict().items()},
                "input": flat(x),
                "logits": flat(logits),
                "probabilities": flat(torch.softmax(logits, dim=-1)[..., 1]),
            }
    doc = {"torch": torch.__version__, "seed": 20261216, "cases": cases}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
