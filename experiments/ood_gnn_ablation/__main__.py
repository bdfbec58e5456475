from experiments.ood_gnn_ablation.cli import main

main()
