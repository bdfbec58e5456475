from experiments.malloc import reexec_with_hugetlb

reexec_with_hugetlb()

from experiments.box_ablation.cli import main  # noqa: E402

main()
