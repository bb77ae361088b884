/**
 * DEMAdamsIntegrator of vibro-openmm: the common CUDA/OpenCL kernels of the ABM4 step
 * (docs/native.md; the definition is the CustomIntegrator of vibro_openmm/engine/integrators.py and
 * the Reference kernel plugin/platforms/reference/src/ReferenceDEMAdamsKernels.cpp).
 *
 * Units: mm, ms, g. DOF convention: x, y of media translate; the z velocity is the angular velocity
 * omega, the z force the torque, the z "mass" the moment of inertia; the z position never moves and
 * the angle accumulates in phi (its z component; x and y, which no step changes, stay on the
 * host). Boundary pseudo-particles (body >= 0) are kinematic: position and
 * velocity from their body's harmonic motion law at the stage time ts.
 *
 * Atoms are in the context's (sorted) order; every per-atom array here follows it (the host permutes
 * them when the context reorders atoms). The Adams history is a ring of 4 slots, each the
 * accelerations (ax, ay, az) and rates (ux, uy, uz) of every atom as three mixed2 rows (6 values,
 * not two mixed4 with unused w: a quarter less traffic); the host passes the slot of a0 (head); a
 * new front is written at the slot of the old a3, so a shift moves no data.
 *
 * Launches: adamsStartupHalf and adamsStartupFull (start-up steps), adamsPredict (every Adams step;
 * it first does what the previous evaluation owes: the PECE history push or the PEC corrector) and
 * adamsCorrect (PECE).
 *
 * Every update uses the operations of the Reference kernel in the same order (e.g.
 * xk + dt*pu*tmask); the per-DOF masks of the CustomIntegrator are 1 or 0 and appear as the branch
 * on body and the z component kept.
 *
 * Defines set by the host: NUM_ATOMS, PADDED_NUM_ATOMS, NUM_HARMONICS, NUM_ROTATIONS (largest
 * numbers of translation and rotation harmonics of a body), LAW_STRIDE (values per body in laws:
 * 7 per translation and 4 per rotation harmonic, then the body's ramp),
 * RMASK (1 where media spins are integrated, else 0), AB0..AB3, AM0..AM3 (Adams weights),
 * USE_MIXED_PRECISION.
 */

#ifdef SUPPORTS_DOUBLE_PRECISION
/** Motion laws are evaluated in double wherever the device has it, as the CustomIntegrator does. */
typedef double lawreal;
#else
typedef float lawreal;
#endif

/** Position of an atom, with the correction of mixed precision. */
inline DEVICE mixed4 adamsLoadPos(GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT posqCorrection, int index) {
#ifdef USE_MIXED_PRECISION
    real4 p1 = posq[index];
    real4 p2 = posqCorrection[index];
    return make_mixed4(p1.x+(mixed) p2.x, p1.y+(mixed) p2.y, p1.z+(mixed) p2.z, p1.w);
#else
    return posq[index];
#endif
}

/** Store the position of an atom (in mixed precision: the float value and its remainder). */
inline DEVICE void adamsStorePos(GLOBAL real4* RESTRICT posq, GLOBAL real4* RESTRICT posqCorrection, int index, mixed4 pos) {
#ifdef USE_MIXED_PRECISION
    posq[index] = make_real4((real) pos.x, (real) pos.y, (real) pos.z, (real) pos.w);
    posqCorrection[index] = make_real4(pos.x-(real) pos.x, pos.y-(real) pos.y, pos.z-(real) pos.z, 0);
#else
    posq[index] = pos;
#endif
}

/** The position as adamsStorePos stores it and adamsLoadPos reads it back. */
inline DEVICE mixed4 adamsStoredPos(mixed4 pos) {
#ifdef USE_MIXED_PRECISION
    const real4 p1 = make_real4((real) pos.x, (real) pos.y, (real) pos.z, (real) pos.w);
    const real4 p2 = make_real4(pos.x-(real) pos.x, pos.y-(real) pos.y, pos.z-(real) pos.z, 0);
    return make_mixed4(p1.x+(mixed) p2.x, p1.y+(mixed) p2.y, p1.z+(mixed) p2.z, p1.w);
#else
    return pos;
#endif
}

/**
 * Acceleration (f + m (g - c v)) / m of the three DOFs of an atom: info = (mass, z mass, linear
 * drag, angular drag); gravity (gx, gy) acts on media only (g = 0 on boundary DOFs, as their drag).
 */
inline DEVICE mixed4 adamsAcceleration(GLOBAL const mm_long* RESTRICT force, int index, mixed4 v, mixed4 info, mixed gx, mixed gy) {
    const mixed scale = ((mixed) 1)/(mixed) 0x100000000;
    const mixed fx = scale*(mixed) force[index];
    const mixed fy = scale*(mixed) force[index+PADDED_NUM_ATOMS];
    const mixed fz = scale*(mixed) force[index+2*PADDED_NUM_ATOMS];
    mixed4 a;
    a.x = (fx + info.x*(gx - info.z*v.x))/info.x;
    a.y = (fy + info.x*(gy - info.z*v.y))/info.x;
    a.z = (fz + info.y*((mixed) 0 - info.w*v.z))/info.y;
    a.w = 0;
    return a;
}

/**
 * The ramp factor s of a body's harmonics at time t and its derivative ds (1/ms), the operations of
 * DEMAdamsIntegratorUtilities::computeRamp: ramp > 0: tau = min(max(t/ramp, 0), 1),
 * s = tau^3 (10 + tau (-15 + 6 tau)), ds = 30 (tau (1 - tau))^2/ramp; ramp = 0: s = 1, ds = 0.
 */
inline DEVICE void adamsRamp(lawreal ramp, lawreal t, lawreal* s, lawreal* ds) {
    if (!(ramp > 0)) {
        *s = 1;
        *ds = 0;
        return;
    }
    lawreal tau = t/ramp;
    tau = (tau < 0 ? (lawreal) 0 : (tau > 1 ? (lawreal) 1 : tau));
    *s = tau*tau*tau*((lawreal) 10 + tau*((lawreal) -15 + tau*(lawreal) 6));
    const lawreal q = tau*((lawreal) 1 - tau);
    *ds = (lawreal) 30*q*q/ramp;
}

/**
 * Position and velocity of a boundary atom at the stage time ts: c + Rot(theta) (X - c) + d and
 * theta' z x Rot(theta) (X - c) + d' (z: 0 and theta'), with theta = theta(ts) - theta(0) and
 * d = d(ts) - d(0) summed over the harmonics of body b, each scaled by the body's ramp factor
 * (adamsRamp; the ramp is the last value of the body's law). kin = (X - c, c).
 */
inline DEVICE void adamsKinematic(lawreal ts, int b, mixed4 kin, GLOBAL const lawreal* RESTRICT laws,
        GLOBAL const int2* RESTRICT lawCounts, mixed4* pos, mixed4* vel) {
    const lawreal rx = kin.x, ry = kin.y, cx = kin.z, cy = kin.w;
    lawreal x = cx + rx, y = cy + ry, vx = 0, vy = 0, omega = 0;
#if NUM_ROTATIONS > 0 || NUM_HARMONICS > 0
    const int2 counts = lawCounts[b];
    GLOBAL const lawreal* law = laws + b*LAW_STRIDE;
    lawreal ramp, rampRate;
    adamsRamp(law[7*NUM_HARMONICS + 4*NUM_ROTATIONS], ts, &ramp, &rampRate);
#endif
#if NUM_ROTATIONS > 0
    lawreal theta = 0;
    for (int r = 0; r < counts.y; r++) {
        GLOBAL const lawreal* h = law + 7*NUM_HARMONICS + 4*r; // amplitude, omega, phase, theta(0)
        const lawreal sine = h[0]*sin(h[1]*ts + h[2]);
        const lawreal term = ramp*sine - h[3];
        const lawreal rate = rampRate*sine + ramp*(h[0]*h[1]*cos(h[1]*ts + h[2]));
        theta = (r == 0 ? term : theta + term);
        omega = (r == 0 ? rate : omega + rate);
    }
    const lawreal c = cos(theta), s = sin(theta);
    // kp = (rx, ry), kq = (-ry, rx)
    x = cx + (c*rx + s*(-ry));
    y = cy + (c*ry + s*rx);
    vx = omega*(c*(-ry) - s*rx);
    vy = omega*(c*rx - s*ry);
#endif
#if NUM_HARMONICS > 0
    lawreal dx = 0, dy = 0, ux = 0, uy = 0;
    for (int k = 0; k < counts.x; k++) {
        GLOBAL const lawreal* h = law + 7*k; // ax, ay, omega, px, py, dx(0), dy(0)
        const lawreal sx = h[0]*sin(h[2]*ts + h[3]);
        const lawreal sy = h[1]*sin(h[2]*ts + h[4]);
        const lawreal hx = ramp*sx - h[5];
        const lawreal hy = ramp*sy - h[6];
        const lawreal rx1 = rampRate*sx + ramp*(h[0]*h[2]*cos(h[2]*ts + h[3]));
        const lawreal ry1 = rampRate*sy + ramp*(h[1]*h[2]*cos(h[2]*ts + h[4]));
        dx = (k == 0 ? hx : dx + hx);
        dy = (k == 0 ? hy : dy + hy);
        ux = (k == 0 ? rx1 : ux + rx1);
        uy = (k == 0 ? ry1 : uy + ry1);
    }
    x += dx;
    y += dy;
#if NUM_ROTATIONS > 0
    vx = vx + ux;
    vy = vy + uy;
#else
    vx = ux;
    vy = uy;
#endif
#endif
    *pos = make_mixed4((mixed) x, (mixed) y, 0, (*pos).w);
    *vel = make_mixed4((mixed) vx, (mixed) vy, (mixed) omega, (*vel).w);
}

/** Slot k of the history of atom i: accelerations a and rates u (x, y, z). */
inline DEVICE void adamsLoadSlot(GLOBAL const mixed2* RESTRICT history, int k, int i, mixed4* a, mixed4* u) {
    const mixed2 p = history[3*k*PADDED_NUM_ATOMS + i];
    const mixed2 q = history[(3*k+1)*PADDED_NUM_ATOMS + i];
    const mixed2 r = history[(3*k+2)*PADDED_NUM_ATOMS + i];
    *a = make_mixed4(p.x, p.y, q.x, 0);
    *u = make_mixed4(q.y, r.x, r.y, 0);
}

inline DEVICE void adamsStoreSlot(GLOBAL mixed2* RESTRICT history, int k, int i, mixed4 a, mixed4 u) {
    history[3*k*PADDED_NUM_ATOMS + i] = make_mixed2(a.x, a.y);
    history[(3*k+1)*PADDED_NUM_ATOMS + i] = make_mixed2(a.z, u.x);
    history[(3*k+2)*PADDED_NUM_ATOMS + i] = make_mixed2(u.y, u.z);
}

/**
 * Put (acceleration, rate) of atom i at its state v and forces in front of the history, at slot
 * front; they are also returned in *a, *u.
 */
inline DEVICE void adamsPush(GLOBAL const mm_long* RESTRICT force, GLOBAL const mixed4* RESTRICT dofInfo, GLOBAL mixed2* RESTRICT history,
        int front, mixed gx, mixed gy, int i, bool media, mixed4 v, mixed4* a, mixed4* u) {
    *a = adamsAcceleration(force, i, v, dofInfo[i], media ? gx : (mixed) 0, media ? gy : (mixed) 0);
    *u = make_mixed4(v.x, v.y, v.z, 0);
    adamsStoreSlot(history, front, i, *a, *u);
}

/**
 * Start-up, first half: the history push at slot head (a0 from the forces at the state), save x, v;
 * half step with a0 (media), the motion law at ts (boundary).
 */
KERNEL void adamsStartupHalf(GLOBAL real4* RESTRICT posq, GLOBAL real4* RESTRICT posqCorrection, GLOBAL mixed4* RESTRICT velm,
        GLOBAL mixed4* RESTRICT xk, GLOBAL mixed4* RESTRICT vk, GLOBAL mixed2* RESTRICT history, int head,
        mixed dt, lawreal ts, GLOBAL const mixed4* RESTRICT kinInfo, GLOBAL const int* RESTRICT bodyOf,
        GLOBAL const lawreal* RESTRICT laws, GLOBAL const int2* RESTRICT lawCounts,
        GLOBAL const mm_long* RESTRICT force, GLOBAL const mixed4* RESTRICT dofInfo, mixed gx, mixed gy) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        mixed4 x = adamsLoadPos(posq, posqCorrection, i);
        mixed4 v = velm[i];
        const int b = bodyOf[i];
        mixed4 a0, u0;
        adamsPush(force, dofInfo, history, head, gx, gy, i, b < 0, v, &a0, &u0);
        xk[i] = x;
        vk[i] = v;
        if (b >= 0)
            adamsKinematic(ts, b, kinInfo[i], laws, lawCounts, &x, &v);
        else {
            const mixed4 x0 = x, v0 = v;
            x.x = x0.x + (mixed) 0.5f*dt*v0.x*(mixed) 1;
            x.y = x0.y + (mixed) 0.5f*dt*v0.y*(mixed) 1;
            v.x = v0.x + (mixed) 0.5f*dt*a0.x;
            v.y = v0.y + (mixed) 0.5f*dt*a0.y;
            v.z = v0.z + (mixed) 0.5f*dt*a0.z;
        }
        adamsStorePos(posq, posqCorrection, i, x);
        velm[i] = v;
    }
}

/** Start-up, second half: the full step with the midpoint velocity and acceleration; phi += dt omega. */
KERNEL void adamsStartupFull(GLOBAL real4* RESTRICT posq, GLOBAL real4* RESTRICT posqCorrection, GLOBAL mixed4* RESTRICT velm,
        GLOBAL const mm_long* RESTRICT force, GLOBAL const mixed4* RESTRICT dofInfo, mixed gx, mixed gy,
        GLOBAL const mixed4* RESTRICT xk, GLOBAL const mixed4* RESTRICT vk, GLOBAL mixed* RESTRICT phi,
        mixed dt, lawreal ts, GLOBAL const mixed4* RESTRICT kinInfo, GLOBAL const int* RESTRICT bodyOf,
        GLOBAL const lawreal* RESTRICT laws, GLOBAL const int2* RESTRICT lawCounts) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        mixed4 x = adamsLoadPos(posq, posqCorrection, i);
        mixed4 v = velm[i];
        const int b = bodyOf[i];
        if (b >= 0)
            adamsKinematic(ts, b, kinInfo[i], laws, lawCounts, &x, &v);
        else {
            const mixed4 ap = adamsAcceleration(force, i, v, dofInfo[i], gx, gy);
            const mixed4 x0 = xk[i], v0 = vk[i], vm = v;
            mixed p = phi[i];
            x.x = x0.x + dt*vm.x*(mixed) 1;
            x.y = x0.y + dt*vm.y*(mixed) 1;
            p = p + dt*vm.z*(mixed) RMASK;
            v.x = v0.x + dt*ap.x;
            v.y = v0.y + dt*ap.y;
            v.z = v0.z + dt*ap.z;
            phi[i] = p;
        }
        adamsStorePos(posq, posqCorrection, i, x);
        velm[i] = v;
    }
}

/**
 * Adams-Moulton corrector of medium atom i from the evaluation at the predicted state (*v on entry:
 * ap from the forces, up = v, both returned), with the history a0..a2, u0..u2 (read by the caller),
 * written into *x (from the saved state), *v and phi. Boundary atoms keep the motion-law state the
 * predictor gave them.
 */
inline DEVICE void adamsCorrectAtom(GLOBAL const mm_long* RESTRICT force, GLOBAL const mixed4* RESTRICT dofInfo, mixed gx, mixed gy,
        GLOBAL const mixed4* RESTRICT xk, GLOBAL const mixed4* RESTRICT vk, GLOBAL mixed* RESTRICT phi, mixed dt, int i,
        mixed4 a0, mixed4 a1, mixed4 a2, mixed4 u0, mixed4 u1, mixed4 u2, mixed4* x, mixed4* v, mixed4* ap, mixed4* up) {
    const mixed4 vp = *v;
    *ap = adamsAcceleration(force, i, vp, dofInfo[i], gx, gy);
    *up = make_mixed4(vp.x, vp.y, vp.z, 0);
    const mixed4 x0 = xk[i], v0 = vk[i];
    mixed p = phi[i];
    const mixed cux = AM0*(*up).x + AM1*u0.x + AM2*u1.x + AM3*u2.x;
    const mixed cuy = AM0*(*up).y + AM1*u0.y + AM2*u1.y + AM3*u2.y;
    const mixed cuz = AM0*(*up).z + AM1*u0.z + AM2*u1.z + AM3*u2.z;
    *x = x0; // z and w are those of the saved state
    (*x).x = x0.x + dt*cux*(mixed) 1;
    (*x).y = x0.y + dt*cuy*(mixed) 1;
    p = p + dt*cuz*(mixed) RMASK;
    (*v).x = v0.x + dt*(AM0*(*ap).x + AM1*a0.x + AM2*a1.x + AM3*a2.x);
    (*v).y = v0.y + dt*(AM0*(*ap).y + AM1*a0.y + AM2*a1.y + AM3*a2.y);
    (*v).z = v0.z + dt*(AM0*(*ap).z + AM1*a0.z + AM2*a1.z + AM3*a2.z);
    phi[i] = p;
}

/**
 * Adams-Bashforth predictor, after what the evaluation before this launch still owes: with
 * correctHead >= 0 (PEC) the corrector of the previous step (history head correctHead; its
 * evaluation becomes the front, at slot head), with push != 0 the history push at slot head (the
 * PECE evaluation at the corrected state, or W_3 after the start-up). Then save x, v and
 * x, v += dt (AB . u, AB . a) (media), the motion law at ts (boundary). With predict = 0 the launch
 * stops after the owed part (the end of a DEMAdamsIntegrator::step call): the same code, so the
 * same bits, whether or not a predictor follows.
 */
KERNEL void adamsPredict(GLOBAL real4* RESTRICT posq, GLOBAL real4* RESTRICT posqCorrection, GLOBAL mixed4* RESTRICT velm,
        GLOBAL mixed4* RESTRICT xk, GLOBAL mixed4* RESTRICT vk, GLOBAL mixed2* RESTRICT history, int head,
        mixed dt, lawreal ts, GLOBAL const mixed4* RESTRICT kinInfo, GLOBAL const int* RESTRICT bodyOf,
        GLOBAL const lawreal* RESTRICT laws, GLOBAL const int2* RESTRICT lawCounts,
        GLOBAL const mm_long* RESTRICT force, GLOBAL const mixed4* RESTRICT dofInfo, mixed gx, mixed gy, int push,
        GLOBAL mixed* RESTRICT phi, int correctHead, int predict) {
    const int k1 = (head+1)&3, k2 = (head+2)&3, k3 = (head+3)&3;
    const bool owed = (correctHead >= 0 || push);
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        const int b = bodyOf[i];
        mixed4 v = velm[i];
        if (b >= 0) {
            // boundary atom: the owed part is the history push (the corrector keeps its state)
            mixed4 x = adamsLoadPos(posq, posqCorrection, i);
            if (owed)
                adamsStoreSlot(history, head, i, adamsAcceleration(force, i, v, dofInfo[i], (mixed) 0, (mixed) 0),
                        make_mixed4(v.x, v.y, v.z, 0));
            if (!predict)
                continue;
            xk[i] = x;
            vk[i] = v;
            adamsKinematic(ts, b, kinInfo[i], laws, lawCounts, &x, &v);
            adamsStorePos(posq, posqCorrection, i, x);
            velm[i] = v;
            continue;
        }
        // medium atom. Slots k1..k3 hold a1..a3 after the front is written at head (and a0..a2 of a
        // corrector with head correctHead); with an owed part a0, u0 are the front this launch writes.
        mixed4 a0, a1, a2, a3, u0, u1, u2, u3, x;
        adamsLoadSlot(history, k1, i, &a1, &u1);
        adamsLoadSlot(history, k2, i, &a2, &u2);
        adamsLoadSlot(history, k3, i, &a3, &u3);
        if (correctHead >= 0) {
            // the corrector gives the position from the saved state
            adamsCorrectAtom(force, dofInfo, gx, gy, xk, vk, phi, dt, i, a1, a2, a3, u1, u2, u3, &x, &v, &a0, &u0);
            x = adamsStoredPos(x); // the corrected position as if stored and read back, as without the fusion
        }
        else
            x = adamsLoadPos(posq, posqCorrection, i);
        if (push) {
            a0 = adamsAcceleration(force, i, v, dofInfo[i], gx, gy);
            u0 = make_mixed4(v.x, v.y, v.z, 0);
        }
        if (owed)
            adamsStoreSlot(history, head, i, a0, u0);
        else
            adamsLoadSlot(history, head, i, &a0, &u0);
        if (!predict) {
            if (correctHead >= 0) {
                adamsStorePos(posq, posqCorrection, i, x);
                velm[i] = v;
            }
            continue;
        }
        xk[i] = x;
        vk[i] = v;
        const mixed4 x0 = x, v0 = v;
        const mixed pux = AB0*u0.x + AB1*u1.x + AB2*u2.x + AB3*u3.x;
        const mixed puy = AB0*u0.y + AB1*u1.y + AB2*u2.y + AB3*u3.y;
        x.x = x0.x + dt*pux*(mixed) 1;
        x.y = x0.y + dt*puy*(mixed) 1;
        v.x = v0.x + dt*(AB0*a0.x + AB1*a1.x + AB2*a2.x + AB3*a3.x);
        v.y = v0.y + dt*(AB0*a0.y + AB1*a1.y + AB2*a2.y + AB3*a3.y);
        v.z = v0.z + dt*(AB0*a0.z + AB1*a1.z + AB2*a2.z + AB3*a3.z);
        adamsStorePos(posq, posqCorrection, i, x);
        velm[i] = v;
    }
}

/** The PECE corrector (its evaluation at the predicted state is not kept in the history). */
KERNEL void adamsCorrect(GLOBAL real4* RESTRICT posq, GLOBAL real4* RESTRICT posqCorrection, GLOBAL mixed4* RESTRICT velm,
        GLOBAL const mm_long* RESTRICT force, GLOBAL const mixed4* RESTRICT dofInfo, mixed gx, mixed gy,
        GLOBAL const mixed4* RESTRICT xk, GLOBAL const mixed4* RESTRICT vk, GLOBAL mixed* RESTRICT phi,
        GLOBAL const mixed2* RESTRICT history, int head, mixed dt, GLOBAL const int* RESTRICT bodyOf) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE) {
        if (bodyOf[i] >= 0)
            continue; // boundary atoms keep the motion-law state the predictor gave them
        mixed4 x, v = velm[i], ap, up, a0, a1, a2, u0, u1, u2;
        adamsLoadSlot(history, head, i, &a0, &u0);
        adamsLoadSlot(history, (head+1)&3, i, &a1, &u1);
        adamsLoadSlot(history, (head+2)&3, i, &a2, &u2);
        adamsCorrectAtom(force, dofInfo, gx, gy, xk, vk, phi, dt, i, a0, a1, a2, u0, u1, u2, &x, &v, &ap, &up);
        adamsStorePos(posq, posqCorrection, i, x);
        velm[i] = v;
    }
}

/**
 * Reordering of atoms, on the device: dst[k*PADDED_NUM_ATOMS + i] = src[k*PADDED_NUM_ATOMS + map[i]]
 * for the slots k < slots, where map[i] is the old index of the atom now at index i.
 */
KERNEL void adamsGather(GLOBAL const mixed4* RESTRICT src, GLOBAL mixed4* RESTRICT dst, GLOBAL const int* RESTRICT map, int slots) {
    for (int j = GLOBAL_ID; j < slots*NUM_ATOMS; j += GLOBAL_SIZE) {
        const int k = j/NUM_ATOMS, i = j - k*NUM_ATOMS;
        dst[k*PADDED_NUM_ATOMS + i] = src[k*PADDED_NUM_ATOMS + map[i]];
    }
}

/** Copy the atom rows of the slots k < slots back after adamsGather. */
KERNEL void adamsCopyBack(GLOBAL const mixed4* RESTRICT src, GLOBAL mixed4* RESTRICT dst, int slots) {
    for (int j = GLOBAL_ID; j < slots*NUM_ATOMS; j += GLOBAL_SIZE) {
        const int k = j/NUM_ATOMS, i = j - k*NUM_ATOMS;
        dst[k*PADDED_NUM_ATOMS + i] = src[k*PADDED_NUM_ATOMS + i];
    }
}

/** adamsGather and adamsCopyBack of a mixed2 array (the history: 12 rows per atom). */
KERNEL void adamsGather2(GLOBAL const mixed2* RESTRICT src, GLOBAL mixed2* RESTRICT dst, GLOBAL const int* RESTRICT map, int slots) {
    for (int j = GLOBAL_ID; j < slots*NUM_ATOMS; j += GLOBAL_SIZE) {
        const int k = j/NUM_ATOMS, i = j - k*NUM_ATOMS;
        dst[k*PADDED_NUM_ATOMS + i] = src[k*PADDED_NUM_ATOMS + map[i]];
    }
}

KERNEL void adamsCopyBack2(GLOBAL const mixed2* RESTRICT src, GLOBAL mixed2* RESTRICT dst, int slots) {
    for (int j = GLOBAL_ID; j < slots*NUM_ATOMS; j += GLOBAL_SIZE) {
        const int k = j/NUM_ATOMS, i = j - k*NUM_ATOMS;
        dst[k*PADDED_NUM_ATOMS + i] = src[k*PADDED_NUM_ATOMS + i];
    }
}

/** adamsGather and adamsCopyBack of a mixed array (phi: one row). */
KERNEL void adamsGather1(GLOBAL const mixed* RESTRICT src, GLOBAL mixed* RESTRICT dst, GLOBAL const int* RESTRICT map) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE)
        dst[i] = src[map[i]];
}

KERNEL void adamsCopyBack1(GLOBAL const mixed* RESTRICT src, GLOBAL mixed* RESTRICT dst) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE)
        dst[i] = src[i];
}

/** adamsGather and adamsCopyBack of an int array (one slot), in one launch each. */
KERNEL void adamsGatherInt(GLOBAL const int* RESTRICT src, GLOBAL int* RESTRICT dst, GLOBAL const int* RESTRICT map) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE)
        dst[i] = src[map[i]];
}

KERNEL void adamsCopyBackInt(GLOBAL const int* RESTRICT src, GLOBAL int* RESTRICT dst) {
    for (int i = GLOBAL_ID; i < NUM_ATOMS; i += GLOBAL_SIZE)
        dst[i] = src[i];
}
