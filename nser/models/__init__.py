"""Neural networks (nn.Modules), their losses and their LightningModules."""
