"""The paper's evaluation with every impact counted: batched Warp episodes (``evaluate``), the same
policy in C MuJoCo (``sim2sim``), statistics (``stats``), the report (``report``) and the model card's
sections made from it (``cards``)."""
