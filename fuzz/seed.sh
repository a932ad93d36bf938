#!/usr/bin/env bash
# Seeds fuzz/corpus/<target>/ with real files: the repository's scenarios and course files,
# SUMO's own examples (/usr/share/sumo), the outputs of a short `riskfield sumo run`, and the
# regression corpus (tests/fuzz-corpus/). Needs target/release/riskfield and SUMO.
set -euo pipefail
cd "$(dirname "$0")/.."
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
rf=target/release/riskfield
c=fuzz/corpus
w=$(mktemp -d)
trap 'rm -rf "$w"' EXIT
for t in course log others params fit_json net routes fcd statistic ssm plan result; do mkdir -p "$c/$t"; done
# A short run among SUMO traffic (FCD of every vehicle, statistic, SSM), and one on the night course.
"$rf" sumo run --scenario sumo-scenarios/night-course-traffic --params 0.544,50,0.05,1.416,40.782,5 \
    --max-time 15 --fcd-all --ssm --out "$w/traffic" >/dev/null
"$rf" sumo run --scenario sumo-scenarios/night-course --risk paper --params 0.544,16.349,0,1.416,40.782 \
    --max-time 10 --out "$w/night" >/dev/null
for r in traffic night; do
    d=$(ls -d "$w/$r"/runs/*/ | head -1)
    cp "$d/fcd.xml" "$c/fcd/$r.fcd.xml"
    cp "$d/statistic.xml" "$c/statistic/$r.statistic.xml"
    cp "$w/$r/course.json" "$c/course/$r.course.json"
    cp "$w/$r"/lane-*.json "$c/course/" 2>/dev/null || true
done
cp "$(ls -d "$w"/traffic/runs/*/ | head -1)/ssm.xml" "$c/ssm/traffic.ssm.xml"
# Plans and driver results of those runs.
for r in traffic night; do
    cp "$w/$r/plan.json" "$c/plan/$r.plan.json"
    cp "$w/$r"/drivers/*.json "$c/result/"
done
cp crates/model/benches/*.json "$c/course/"
printf '{"centerline": [[0.0, 0.0], [100.0, 0.0], [200.0, 10.0]],\n "obstacles": [[150.0, 5.0]],\n "obstacle_diameter": 0.3, "target_speed": 20.0, "lane_width": 3.0}\n' > "$c/course/readme.json"
# Logs and road users: simulate writes the log; the road users are a leader and a parked car.
"$rf" simulate --course "$c/course/readme.json" --params 0.544,16.349,0,1.416,40.782 --steps 40 --seed 1 --out "$c/log/sim.csv" >/dev/null
printf 't,x,y,v,psi,u1,u2\n0,0,0,20,0,0.1,0\n0.1,2,0,20.01,0,0,-0.05\n' > "$c/log/controls.csv"
printf 't,id,x,y,psi,v,length,width\n0,lead,60,0,0,10,4.5,1.8\n0,park,120,3,0,0,4.5,1.8\n10,lead,160,0,0,10,4.5,1.8\n10,park,120,3,0,0,4.5,1.8\n' > "$c/others/others.csv"
"$rf" simulate --course "$c/course/readme.json" --risk path --params 0.544,50,0.05,1.416,40.782,5 --others "$c/others/others.csv" \
    --steps 20 --seed 2 --out "$c/log/path.csv" >/dev/null
# Driver parameters (CSV and JSON) and fit files.
printf 'id,A,B,C,D,E\nd1,0.544,16.349,0,1.416,40.782\nd2,1,2,3,4,5\n' > "$c/params/drivers.csv"
printf 'A,B,C,D,E,F\n0.544,50,0.05,1.416,40.782,5\n' > "$c/params/path.csv"
printf '[{"id": "x", "params": [1, 2, 3, 4, 5]}, {"A": 1, "B": 2, "C": 3, "D": 4, "E": 5}]\n' > "$c/params/list.json"
"$rf" fit --course "$c/course/readme.json" --log "$c/log/sim.csv" --preview 1.2 --out "$c/fit_json/fit.json" >/dev/null
"$rf" fit --course "$c/course/readme.json" --log "$c/log/sim.csv" --preview-grid 1.0,1.2 --segments obstacles --no-intervals --out "$c/fit_json/segments.json" >/dev/null
cp "$c"/fit_json/*.json "$c/params/"
# SUMO networks, routes and additionals: ours and SUMO's examples (the smaller ones).
cp sumo-scenarios/night-course/night-course.net.xml "$c/net/"
find /usr/share/sumo -name '*.net.xml' -size -200k | head -20 | while read -r f; do cp "$f" "$c/net/$(echo "$f" | tr / _)"; done
cp sumo-scenarios/*/*.rou.xml sumo-scenarios/night-course/night-course.add.xml "$c/routes/"
find /usr/share/sumo \( -name '*.rou.xml' -o -name '*.add.xml' \) -size -100k | head -20 | while read -r f; do cp "$f" "$c/routes/$(echo "$f" | tr / _)"; done
# Every input that once crashed or hung a target.
for t in "$c"/*; do
    t=$(basename "$t")
    [ -d "tests/fuzz-corpus/$t" ] && cp tests/fuzz-corpus/"$t"/* "$c/$t/" 2>/dev/null || true
done
for t in "$c"/*; do echo "$(basename "$t"): $(ls "$t" | wc -l) files"; done
