/**
 * DEM contact force of vibro-openmm: the common CUDA/OpenCL kernels (docs/model.md sections 2, 2a,
 * 3, 4, 5, 7; docs/gpu.md).
 *
 * Units: mm, ms, g (N, mJ, m/s). The z velocity of a particle is its angular velocity omega, its z
 * force the torque about z. Atoms are in the context's (sorted) order; per-contact state is indexed
 * by System particle index (atomIndex maps sorted -> System), so it needs no reordering.
 *
 * Neighbours come from a cell list of our own, built at every evaluation (linkDEMCells; the
 * context empties its lists, and zeroes the largest overlap, with its own buffers): square cells,
 * of a side (1/invCellSize, set by the host) at least the largest distance at which two particles
 * can interact, laid on a torus of NUM_CELLS = 2^GRID_BITS columns x 2^(log2 NUM_CELLS - GRID_BITS)
 * rows (each at least 4) of linked lists: the cells around an atom never share a list, and a list
 * that cells far apart share holds only atoms that the distance test rejects. The pair kernel
 * computes each pair once, from the atom whose half shell (its own cell, later atoms only, and the
 * cells (+1, 0), (-1, +1), (0, +1), (+1, +1)) holds the other, and adds the partner's force and
 * torque too (fixed-point atomics); where the atoms alone would leave the device idle an atom's
 * five cells are shared by up to 5 work items. Work groups take chunks of work items on demand.
 *
 * Defines set by the host: NUM_ATOMS, PADDED_NUM_ATOMS, WORK_GROUP_SIZE, NUM_TYPES, NUM_CELLS,
 * SLOTS (open contacts, and touches of one sample, per medium particle), FUSED (elastic term of medium pairs computed
 * here), USE_MIXED_PRECISION, DEM_CUDA (the CUDA platform: its atomic and bit-cast functions).
 *
 * Geometry and force law are evaluated in `mixed` (double in mixed and double precision, with the
 * mixed-precision position correction; sqrt rather than SQRT, which is single precision in mixed
 * mode), so that the overlap R_i + R_j - d, a small difference of large numbers, keeps its digits.
 */

/** Cells of an atom's half shell: its own, then (+1, 0), (-1, +1), (0, +1), (+1, +1). */
#define DEM_CELLS 5

#define ROLE_BOUNDARY 1
#define PAIR_FIELDS 8

/** Keep the largest of non-negative floats in *dest, as the int bits that order like them. */
inline DEVICE void demAtomicMaxFloat(GLOBAL int* RESTRICT dest, float value) {
#ifdef DEM_CUDA
    atomicMax(dest, __float_as_int(value));
#else
    atomic_max(dest, as_int(value));
#endif
}

/** Put value in *dest and return what was there. */
inline DEVICE int demAtomicExchange(GLOBAL int* RESTRICT dest, int value) {
#ifdef DEM_CUDA
    return atomicExch(dest, value);
#else
    return atomic_xchg(dest, value);
#endif
}

/**
 * The linked list (0 .. NUM_CELLS - 1) of cell (ix, iy): column ix mod 2^GRID_BITS, row iy mod
 * NUM_CELLS / 2^GRID_BITS (two's complement: negative cells wrap too). Neighbouring cells are
 * neighbouring lists, so the atoms of a work group read few cache lines of cellHead.
 */
inline DEVICE int demCellHash(int ix, int iy) {
    return (int) ((((unsigned int) ix) & ((1u << GRID_BITS)-1)) |
                  ((((unsigned int) iy) << GRID_BITS) & (unsigned int) (NUM_CELLS-1)));
}

/** Fixed-point (2^-32) conversion of a force component, kept in mixed precision. */
inline DEVICE mm_ulong demToFixed(mixed x) {
    return (mm_ulong) ((mm_long) (x*(mixed) 0x100000000));
}

/** Position of a particle (x, y), with the correction of mixed precision. */
inline DEVICE mixed2 demLoadPos(GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT posqCorrection, int index) {
#ifdef USE_MIXED_PRECISION
    real4 p1 = posq[index];
    real4 p2 = posqCorrection[index];
    return make_mixed2(p1.x+(mixed) p2.x, p1.y+(mixed) p2.y);
#else
    real4 p = posq[index];
    return make_mixed2(p.x, p.y);
#endif
}

/**
 * The cell (ix, iy) = floor((x, y) invCellSize) of an atom, from its mixed-precision position (so
 * that cells stay exact far from the origin).
 */
inline DEVICE int2 demCellOf(GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT posqCorrection,
        int atom, mixed invCellSize) {
    const mixed2 q = demLoadPos(posq, posqCorrection, atom);
    return make_int2((int) floor(q.x*invCellSize), (int) floor(q.y*invCellSize));
}

/** Append one finished event to the buffer if it has room; return whether it was stored. */
inline DEVICE bool demAppendEvent(GLOBAL int* RESTRICT eventCount, int eventCapacity, GLOBAL int4* RESTRICT eventIds,
        GLOBAL mixed4* RESTRICT eventA, GLOBAL mixed4* RESTRICT eventB, int medium, int boundary, int serial,
        mixed tStart, mixed duration, mixed4 a, mixed4 b) {
    int index = ATOMIC_ADD(eventCount, 1);
    if (index >= eventCapacity) {
        // Full: give the place back; the contact stays pending and is stored after the next drain.
        ATOMIC_ADD(eventCount, -1);
        return false;
    }
    eventIds[index] = make_int4(medium, boundary, serial, 0);
    eventA[index] = make_mixed4(tStart, duration, a.y, a.z);
    eventB[index] = make_mixed4(a.w, b.x, b.y, b.z);
    return true;
}

/**
 * Compute the contact of atom1 (the calling thread's) with atom2 (sorted indices), once for the
 * pair: the force and torque on atom1, in 2^-32 fixed point, go to f1 (x, y, z = torque), those on
 * atom2 atomically to the force buffer; fixed-point sums do not depend on the order in which the
 * contacts are added. The pair's elastic energy goes to *energy. At a sample, a boundary pair in
 * contact is appended to its medium's touches of the sample (closeDEMContacts merges them into
 * contacts with body surfaces): the boundary particle (System index), touchA = (F_n n_x, F_n n_y,
 * u_n, u_t), touchB = (F_n, delta, |F_t u_t|, 0).
 */
DEVICE void demProcessPair(int atom1, int atom2, mixed4 p1, mixed4 v1, int info1, mixed4 p2, mixed4 v2, int info2,
        mm_long* f1x, mm_long* f1y, mm_long* f1z, GLOBAL mm_ulong* RESTRICT forceBuffers, mixed* energy,
        GLOBAL const mixed4* RESTRICT particleParams, GLOBAL const mixed4* RESTRICT arcStart,
        GLOBAL const mixed4* RESTRICT arcEnd, GLOBAL const int4* RESTRICT particleInfo,
        GLOBAL const mixed2* RESTRICT rotations, GLOBAL const mixed* RESTRICT pairParams,
        int normalLaw, int tangentialLaw, int rollingLaw, mixed cutoffSquared, GLOBAL const int* RESTRICT atomIndex,
        int doSample, GLOBAL int* RESTRICT touchCount, GLOBAL int* RESTRICT touchPartner,
        GLOBAL mixed4* RESTRICT touchA, GLOBAL mixed4* RESTRICT touchB, GLOBAL int* RESTRICT lostCount,
        mixed* worst) {
    // info: type + 65536*role. p: (x, y, radius, -); v: (vx, vy, omega, 1/m).
    const int role1 = info1 >> 16, role2 = info2 >> 16;
    if (role1 == ROLE_BOUNDARY && role2 == ROLE_BOUNDARY)
        return;
    const mixed sx = p1.x-p2.x, sy = p1.y-p2.y;
    if (sx*sx+sy*sy >= cutoffSquared)
        return;
    // i is a medium particle; j the other (the boundary pseudo-particle of a boundary pair).
    const bool swapped = (role1 == ROLE_BOUNDARY);
    const bool boundary = (role1 == ROLE_BOUNDARY || role2 == ROLE_BOUNDARY);
    const mixed4 pi = (swapped ? p2 : p1), vi = (swapped ? v2 : v1);
    mixed4 pj = (swapped ? p1 : p2), vj = (swapped ? v1 : v2);
    const int typei = (swapped ? info2 : info1) & 0xFFFF, typej = (swapped ? info1 : info2) & 0xFFFF;
    const int sortedJ = (swapped ? atom1 : atom2);
    mixed nx, ny, delta, fraction, ai, aj, rstar, mstar, cx = 0, cy = 0;
    if (boundary) {
        // the arc of j: particleParams (0, body-frame n, curvature), its joint lines arcStart and
        // arcEnd; its normal rotated with the body, the contact point (cx, cy) relative to P_j and
        // the body's velocity there
        const mixed4 par = particleParams[sortedJ];
        mixed nbx = par.y, nby = par.z;
        const int slot = particleInfo[sortedJ].z;
        if (slot >= 0) {
            const mixed2 cs = rotations[slot];
            const mixed x = cs.x*nbx-cs.y*nby, y = cs.y*nbx+cs.x*nby;
            nbx = x;
            nby = y;
        }
        const mixed ux = pi.x-pj.x, uy = pi.y-pj.y;
        const mixed4 s0 = arcStart[sortedJ], s1 = arcEnd[sortedJ];
        if (!demArcContact(ux, uy, nbx, nby, par.w, s0.x, s0.y, s0.z, s0.w, s1.x, s1.y, s1.z, s1.w, pi.z,
                           &delta, &nx, &ny))
            return;
        fraction = delta/pi.z;
        ai = pi.z-0.5f*delta;
        aj = 0;
        cx = ux-ai*nx;
        cy = uy-ai*ny;
        vj.x -= vj.z*cy;
        vj.y += vj.z*cx;
        rstar = demArcRadius(pi.z, par.w);
        mstar = (vi.w > 0 ? 1/vi.w : (mixed) 0);
    }
    else {
        const mixed dx = pi.x-pj.x, dy = pi.y-pj.y;
        const mixed d2 = dx*dx+dy*dy, rsum = pi.z+pj.z;
        if (d2 >= rsum*rsum || d2 == 0)
            return;
        const mixed d = sqrt(d2);
        nx = dx/d;
        ny = dy/d;
        delta = rsum-d;
        fraction = delta/(pi.z < pj.z ? pi.z : pj.z);
        ai = pi.z-0.5f*delta;
        aj = pj.z-0.5f*delta;
        rstar = pi.z*pj.z/rsum;
        const mixed invm = vi.w+vj.w;
        mstar = (invm > 0 ? 1/invm : (mixed) 0);
    }
    const mixed tx = -ny, ty = nx;
    if (fraction > *worst)
        *worst = fraction;
    const mixed spin = ai*vi.z+aj*vj.z;
    const mixed ux = vi.x-vj.x-spin*tx, uy = vi.y-vj.y-spin*ty;
    const mixed un = ux*nx+uy*ny, ut = ux*tx+uy*ty;
    GLOBAL const mixed* par = pairParams+(typei*NUM_TYPES+typej)*PAIR_FIELDS;
    const mixed eStar = par[0], damping = par[1], kn = par[2], mu = par[3], gammaT = par[4], muR = par[5];
    // the laws of DEMContactLaws.h, compiled in front of this file
    const mixed k = demPairStiffness(normalLaw, eStar, kn, rstar);
    const mixed sqrtDelta = (normalLaw == DEM_NORMAL_LINEAR ? (mixed) 0 : sqrt(delta));
    const mixed rootSqrtDelta = (normalLaw == DEM_NORMAL_TSUJI ? sqrt(sqrtDelta) : (mixed) 0);
    const mixed elastic = demElasticForce(normalLaw, k, delta, sqrtDelta);
    const mixed damp = demDampingForce(normalLaw, demPairDamping(normalLaw, damping, k, mstar), sqrtDelta,
                                       rootSqrtDelta, un);
    const mixed pairEnergy = demElasticEnergy(normalLaw, k, delta, elastic);
    const mixed fn = demNormalForce(elastic, damp);
    const mixed ft = demTangentialForce(tangentialLaw, mu, gammaT*mstar, fn, ut);
#ifdef FUSED
    const mixed fnApplied = fn;
    *energy += pairEnergy;
#else
    // A CustomNonbondedForce supplies the elastic term of medium pairs.
    const mixed fnApplied = (boundary ? fn : fn-elastic);
    if (boundary)
        *energy += pairEnergy;
#endif
    const mixed fx = fnApplied*nx+ft*tx, fy = fnApplied*ny+ft*ty;
    // torque on j: about its centre, or for an arc the moment about P_j of the force at the contact point
    mixed mi = -ai*ft, mj = (boundary ? -(cx*fy-cy*fx) : -aj*ft);
    if (rollingLaw == DEM_ROLLING_CONSTANT && vi.z != vj.z) {
        const mixed mr = demRollingTorque(rollingLaw, muR*rstar, fn, vi.z, vj.z);
        mi += mr;
        mj -= mr;
    }
    // Force and torque on atom1 (f, mi act on the medium i, -f, mj on j).
    const mixed sign1 = (swapped ? (mixed) -1 : (mixed) 1);
    *f1x += (mm_long) demToFixed(sign1*fx);
    *f1y += (mm_long) demToFixed(sign1*fy);
    *f1z += (mm_long) demToFixed(swapped ? mj : mi);
    // the partner's: the same values, negated (the fixed-point conversion truncates toward zero,
    // so demToFixed(-x) = -demToFixed(x) and the pair's forces cancel exactly)
    ATOMIC_ADD(&forceBuffers[atom2], demToFixed(-sign1*fx));
    ATOMIC_ADD(&forceBuffers[atom2+PADDED_NUM_ATOMS], demToFixed(-sign1*fy));
    ATOMIC_ADD(&forceBuffers[atom2+2*PADDED_NUM_ATOMS], demToFixed(swapped ? mi : mj));
    if (boundary && doSample) {
        const int medium = atomIndex[swapped ? atom2 : atom1];
        const int k = ATOMIC_ADD(&touchCount[medium], 1);
        if (k < SLOTS) {
            touchPartner[medium*SLOTS+k] = atomIndex[sortedJ];
            touchA[medium*SLOTS+k] = make_mixed4(fn*nx, fn*ny, un, ut);
            touchB[medium*SLOTS+k] = make_mixed4(fn, delta, fabs(ft*ut), 0);
        }
        else
            ATOMIC_ADD(lostCount, 1);
    }
}

/** Data of one atom for demProcessPair: p (x, y, radius, -), v (vx, vy, omega, 1/m), type + 65536 role. */
inline DEVICE void demLoadAtom(int atom, GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT posqCorrection,
        GLOBAL const mixed4* RESTRICT velm, GLOBAL const mixed4* RESTRICT particleParams,
        GLOBAL const int4* RESTRICT particleInfo, mixed4* p, mixed4* v, int* info) {
    const mixed2 q = demLoadPos(posq, posqCorrection, atom);
    *p = make_mixed4(q.x, q.y, particleParams[atom].x, 0);
    *v = velm[atom];
    const int4 in = particleInfo[atom];
    *info = in.x+65536*in.y;
}

/** (x, y, radius, role) of an atom in real precision, for demCandidate. */
inline DEVICE real4 demQuick(GLOBAL const real4* RESTRICT posq, GLOBAL const real2* RESTRICT radiusRole, int atom) {
    const real4 p = posq[atom];
    const real2 rr = radiusRole[atom];
    return make_real4(p.x, p.y, rr.x, rr.y);
}

/**
 * Quick test in the context's real precision on (x, y, radius, role): can the pair touch? Media
 * pairs within a little more than R_i + R_j, boundary pairs within the cutoff (checkSquared, with a
 * margin), never two boundary particles. demProcessPair then decides exactly.
 */
inline DEVICE bool demCandidate(real4 q1, real4 q2, real checkSquared) {
    if (q1.w != 0 && q2.w != 0)
        return false;
    const real dx = q1.x-q2.x, dy = q1.y-q2.y;
    const real r2 = dx*dx+dy*dy;
    if (q1.w != 0 || q2.w != 0)
        return r2 < checkSquared;
    const real reach = (q1.z+q2.z)*(real) 1.001f;
    return r2 < reach*reach;
}

/**
 * Put every atom into the list of its cell (an atomic exchange of the list's head). Lists hold
 * atom + 1 (0 ends a list), so that the context's clearing of its buffers before every evaluation
 * empties them (cellHead is one of its autoclear buffers).
 */
KERNEL void linkDEMCells(GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT posqCorrection,
        mixed invCellSize, GLOBAL int* RESTRICT cellHead, GLOBAL int* RESTRICT cellNext) {
    for (int atom = GLOBAL_ID; atom < NUM_ATOMS; atom += GLOBAL_SIZE) {
        const int2 cell = demCellOf(posq, posqCorrection, atom, invCellSize);
        cellNext[atom] = demAtomicExchange(&cellHead[demCellHash(cell.x, cell.y)], atom+1);
    }
}

/**
 * Forces, torques and elastic energy of all contacts: NUM_ATOMS split work items, split per atom.
 * Work item w takes atom w / split and, of the 5 cells of its half shell (DEM_CELLS), those c with
 * c mod split = w mod split (split = 1 for large systems; up to 5 where the atoms alone would leave
 * the device idle, shortening each thread's chain of dependent loads). In those cells' lists (the
 * own cell's later atoms only), the atoms that pass the quick test in the context's real precision
 * on (x, y, radius, role) are computed in mixed precision (demProcessPair); the forces on this atom
 * are summed in fixed point and added atomically (other work items add to it too: its other cells,
 * and the pairs of which it is the partner). Fixed-point sums are exact, so the result depends
 * neither on the split nor on the order. Boundary pseudo-particles get their contact forces too
 * (never from each other). The cell of atom1 is computed as linkDEMCells computed it.
 *
 * The work items come in chunks of one work group. Group g takes chunk g, then the next chunk not
 * yet taken (nextChunk counts the chunks handed out beyond the launch's groups; the context zeroes
 * it before every evaluation): a group whose atoms had few contacts takes more chunks, and no group
 * waits for a second wave of the launch's groups to run the work of the first's. (The platform
 * caps a launch at 6 work groups per multiprocessor, more than fit at once at this kernel's
 * registers: with a fixed stride over the atoms the groups that start last each ran a full share
 * of them, in a half-empty second wave.)
 */
KERNEL void computeDEMContacts(GLOBAL mm_ulong* RESTRICT forceBuffers, GLOBAL mixed* RESTRICT energyBuffer,
        GLOBAL const real4* RESTRICT posq, GLOBAL const real4* RESTRICT posqCorrection, GLOBAL const mixed4* RESTRICT velm,
        GLOBAL const mixed4* RESTRICT particleParams, GLOBAL const int4* RESTRICT particleInfo,
        GLOBAL const mixed2* RESTRICT rotations, GLOBAL const mixed* RESTRICT pairParams,
        int normalLaw, int tangentialLaw, int rollingLaw, mixed cutoffSquared, int includeEnergy,
        GLOBAL const int* RESTRICT atomIndex,
        int doSample, GLOBAL int* RESTRICT touchCount, GLOBAL int* RESTRICT touchPartner,
        GLOBAL mixed4* RESTRICT touchA, GLOBAL mixed4* RESTRICT touchB, GLOBAL int* RESTRICT lostCount,
        GLOBAL const int* RESTRICT cellHead, GLOBAL const int* RESTRICT cellNext, mixed invCellSize,
        GLOBAL const real2* RESTRICT radiusRole, real checkSquared, GLOBAL int* RESTRICT stepOverlap,
        int overlapStep, int split, GLOBAL int* RESTRICT nextChunk, GLOBAL const mixed4* RESTRICT arcStart,
        GLOBAL const mixed4* RESTRICT arcEnd) {
    const int numChunks = (NUM_ATOMS*split+LOCAL_SIZE-1)/LOCAL_SIZE;
    mixed energy = 0, worst = 0;
    LOCAL float localWorst[WORK_GROUP_SIZE];
    LOCAL int localChunk;
    for (int chunk = GROUP_ID; chunk < numChunks; ) {
        const int w = chunk*LOCAL_SIZE+LOCAL_ID;
        const int atom1 = w/split;
        if (w < NUM_ATOMS*split) {
            const real4 q1 = demQuick(posq, radiusRole, atom1);
            const int2 cell = demCellOf(posq, posqCorrection, atom1, invCellSize);
            bool loaded = false;
            mixed4 p1, v1;
            int info1;
            mm_long fx = 0, fy = 0, fz = 0;
            for (int c = w-atom1*split; c < DEM_CELLS; c += split) {
                const int cx = cell.x+(c == 1 ? 1 : (c == 0 ? 0 : c-3)), cy = cell.y+(c < 2 ? 0 : 1);
                for (int entry = cellHead[demCellHash(cx, cy)]; entry != 0; entry = cellNext[entry-1]) {
                    const int atom2 = entry-1;
                    // in the own cell the later atoms only; the distance test rejects the atoms of
                    // a far cell that shares the list
                    if ((c == 0 && atom2 <= atom1) || !demCandidate(q1, demQuick(posq, radiusRole, atom2), checkSquared))
                        continue;
                    if (!loaded) {
                        demLoadAtom(atom1, posq, posqCorrection, velm, particleParams, particleInfo, &p1, &v1, &info1);
                        loaded = true;
                    }
                    mixed4 p2, v2;
                    int info2;
                    demLoadAtom(atom2, posq, posqCorrection, velm, particleParams, particleInfo, &p2, &v2, &info2);
                    demProcessPair(atom1, atom2, p1, v1, info1, p2, v2, info2, &fx, &fy, &fz, forceBuffers, &energy,
                            particleParams, arcStart, arcEnd, particleInfo, rotations, pairParams, normalLaw,
                            tangentialLaw, rollingLaw, cutoffSquared, atomIndex, doSample, touchCount, touchPartner,
                            touchA, touchB, lostCount, &worst);
                }
            }
            if (fx != 0 || fy != 0 || fz != 0) {
                ATOMIC_ADD(&forceBuffers[atom1], (mm_ulong) fx);
                ATOMIC_ADD(&forceBuffers[atom1+PADDED_NUM_ATOMS], (mm_ulong) fy);
                ATOMIC_ADD(&forceBuffers[atom1+2*PADDED_NUM_ATOMS], (mm_ulong) fz);
            }
        }
        if (numChunks <= NUM_GROUPS)
            break;
        // every work item has read localChunk before it is overwritten
        SYNC_THREADS;
        if (LOCAL_ID == 0)
            localChunk = NUM_GROUPS+ATOMIC_ADD(nextChunk, 1);
        SYNC_THREADS;
        chunk = localChunk;
    }
    if (includeEnergy)
        energyBuffer[GLOBAL_ID] += energy;
    // the largest overlap of the work group into the overlap record's element of this step, one
    // atomic per group (every thread gets here); overlapStep < 0: an evaluation without forces
    localWorst[LOCAL_ID] = (float) worst;
    SYNC_THREADS;
    if (LOCAL_ID == 0) {
        float groupWorst = 0;
        for (int k = 0; k < LOCAL_SIZE; k++)
            if (localWorst[k] > groupWorst)
                groupWorst = localWorst[k];
        if (groupWorst > 0 && overlapStep >= 0)
            demAtomicMaxFloat(&stepOverlap[overlapStep], groupWorst);
    }
}

/**
 * Event bookkeeping after the pair kernel, one thread per System particle (docs/model.md section
 * 7). A contact is one medium touching one body surface: the open contact slots of a medium hold
 * the boundary particle of first touch (slotPartner, System index; boundaryBody names its body),
 * slotA = (t_start, v_n, v_t, f_max) and slotB = (delta_max, w_n, w_t, n_steps). mode 0 (a sample,
 * whose number is serial): retry the pending events; merge the sample's touches (the pair
 * kernel's, taken in order of the boundary particle, so that the sums do not depend on the order
 * of the pair kernel's atomics) per body into the open contact of that body, which goes on, or
 * into a new one; close the open contacts whose body the medium no longer touches (appending
 * their events). mode 1 (a drain; serial and the times unused): retry the pending contacts only.
 */
KERNEL void closeDEMContacts(int mode, int serial, mixed sampleTime, mixed sampleDt,
        GLOBAL const int* RESTRICT boundaryBody, GLOBAL int* RESTRICT slotPartner, GLOBAL int* RESTRICT slotSeen,
        GLOBAL mixed4* RESTRICT slotA, GLOBAL mixed4* RESTRICT slotB, GLOBAL mixed* RESTRICT slotClose,
        GLOBAL int* RESTRICT touchCount, GLOBAL const int* RESTRICT touchPartner, GLOBAL const mixed4* RESTRICT touchA,
        GLOBAL const mixed4* RESTRICT touchB, GLOBAL int* RESTRICT lostCount, GLOBAL int* RESTRICT eventCount,
        int eventCapacity, GLOBAL int4* RESTRICT eventIds, GLOBAL mixed4* RESTRICT eventA,
        GLOBAL mixed4* RESTRICT eventB) {
    for (int medium = GLOBAL_ID; medium < NUM_ATOMS; medium += GLOBAL_SIZE) {
        const int base = medium*SLOTS;
        for (int k = base; k < base+SLOTS; k++) {
            const int partner = slotPartner[k];
            if (partner <= -2) {
                // Pending: finished at an earlier sample while the buffer was full.
                if (demAppendEvent(eventCount, eventCapacity, eventIds, eventA, eventB, medium, -2-partner, slotSeen[k],
                        slotA[k].x, slotClose[k], slotA[k], slotB[k]))
                    slotPartner[k] = -1;
            }
        }
        if (mode != 0)
            continue;
        // the sample's touches in order of their boundary particle (an insertion sort of indices)
        const int touches = min(touchCount[medium], SLOTS);
        int order[SLOTS];
        for (int n = 0; n < touches; n++) {
            int m = n;
            for (; m > 0 && touchPartner[base+order[m-1]] > touchPartner[base+n]; m--)
                order[m] = order[m-1];
            order[m] = n;
        }
        int merged = 0; // bit n: touch n belongs to a contact
        for (int k = base; k < base+SLOTS; k++) {
            const int partner = slotPartner[k];
            if (partner < 0)
                continue;
            const int body = boundaryBody[partner];
            mixed fx = 0, fy = 0, powerN = 0, powerT = 0, delta = 0;
            bool touched = false;
            for (int n = 0; n < touches; n++) {
                const int t = order[n];
                if (boundaryBody[touchPartner[base+t]] != body)
                    continue;
                const mixed4 a = touchA[base+t], b = touchB[base+t];
                fx += a.x;
                fy += a.y;
                powerN += b.x*(-a.z);
                powerT += b.z;
                delta = max(delta, b.y);
                merged |= 1 << t;
                touched = true;
            }
            if (touched) {
                mixed4 a = slotA[k], b = slotB[k];
                a.w = max(a.w, sqrt(fx*fx+fy*fy));
                b.x = max(b.x, delta);
                b.y += powerN*sampleDt;
                b.z += powerT*sampleDt;
                b.w += 1;
                slotA[k] = a;
                slotB[k] = b;
                slotSeen[k] = serial;
            }
            else {
                const mixed duration = slotB[k].w*sampleDt;
                if (demAppendEvent(eventCount, eventCapacity, eventIds, eventA, eventB, medium, partner, serial,
                        slotA[k].x, duration, slotA[k], slotB[k]))
                    slotPartner[k] = -1;
                else {
                    // Pending: slotSeen keeps the serial of the closing sample, slotClose the duration.
                    slotPartner[k] = -2-partner;
                    slotSeen[k] = serial;
                    slotClose[k] = duration;
                }
            }
        }
        // new contacts: the remaining touches, one contact per body, opened at its first touch (the
        // largest normal force, the first of equal ones)
        int k = base;
        for (int n = 0; n < touches; n++) {
            if ((merged >> order[n]) & 1)
                continue;
            const int body = boundaryBody[touchPartner[base+order[n]]];
            int first = order[n];
            mixed fx = 0, fy = 0, delta = 0;
            for (int m = n; m < touches; m++) {
                const int t = order[m];
                if (((merged >> t) & 1) || boundaryBody[touchPartner[base+t]] != body)
                    continue;
                fx += touchA[base+t].x;
                fy += touchA[base+t].y;
                delta = max(delta, touchB[base+t].y);
                if (touchB[base+t].x > touchB[base+first].x)
                    first = t;
                merged |= 1 << t;
            }
            while (k < base+SLOTS && slotPartner[k] != -1)
                k++;
            if (k == base+SLOTS) {
                ATOMIC_ADD(lostCount, 1);
                continue;
            }
            const mixed4 a = touchA[base+first];
            slotPartner[k] = touchPartner[base+first];
            slotSeen[k] = serial;
            slotA[k] = make_mixed4(sampleTime, -a.z, a.w, sqrt(fx*fx+fy*fy));
            slotB[k] = make_mixed4(delta, 0, 0, 1);
        }
        touchCount[medium] = 0;
    }
}

/**
 * Store the rotations (cos, sin) of the rotating bodies first .. first + count - 1 (count <= 4,
 * CommonCalcDEMContactForceKernel::RotationsPerLaunch), given as arguments, in the table that the
 * pair kernel reads (one thread; queued like any launch, so the host does not wait for the device).
 */
KERNEL void setDEMRotations(GLOBAL mixed2* RESTRICT rotations, int first, int count, mixed c0, mixed s0,
        mixed c1, mixed s1, mixed c2, mixed s2, mixed c3, mixed s3) {
    if (GLOBAL_ID != 0)
        return;
    if (count > 0)
        rotations[first] = make_mixed2(c0, s0);
    if (count > 1)
        rotations[first + 1] = make_mixed2(c1, s1);
    if (count > 2)
        rotations[first + 2] = make_mixed2(c2, s2);
    if (count > 3)
        rotations[first + 3] = make_mixed2(c3, s3);
}
